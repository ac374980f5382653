"""Replay an rths log: its messages re-published with their recorded timing, as ``ros2 bag play``.

:class:`Player` streams a log's messages in ``log_time`` order (file order, put right by a
bounded reorder window: events are written from their own queue and may sit a little behind
the steps in the file) and hands each to a ``publish`` callable when its time comes: message i
is due ``(log_time_i − log_time_0) / rate`` after the start of the pass. A
:class:`PlaybackControl` pauses, resumes, steps (one message while paused) and stops it from
another thread (the keyboard); a pause shifts the timeline by its length, so what follows keeps
its recorded spacing; messages stepped while paused advance the timeline, so after a resume
the next message is due its recorded interval after the last one stepped.

:func:`zenoh_publisher` gives the ``publish`` of ``rths replay``: one Zenoh publisher per
topic under :meth:`messages.keys.Keys.log` of the replay namespace (``rths_replay/<run_id>/
log/step`` …), payload the record's JSON as recorded, attachment its ``log_time`` (u64 LE ns).
"""

from __future__ import annotations

import heapq
import itertools
import math
import struct
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass, field
from typing import Any

from daemon.errors import InputError
from daemon.log.columns import time_window
from daemon.log.reader import LogMessage, LogReader, UnknownTopicError
from messages.keys import InvalidRunIdError, Keys

__all__ = [
    "LOG_TIME",
    "PlayOptions",
    "PlayReport",
    "PlaybackControl",
    "Player",
    "in_time_order",
    "keyboard",
    "select_topics",
    "wait_for_subscribers",
    "zenoh_publisher",
]

LOG_TIME = struct.Struct("<Q")
"""Attachment of every replayed sample: the message's recorded log_time (ns)."""
_REORDER_NS = 2_000_000_000
_REORDER_MAX = 50_000


@dataclass(frozen=True)
class PlayOptions:
    """How to play a log (``ros2 bag play`` names in brackets).

    Parameters
    ----------
    rate
        Playback speed factor (-): 2 plays twice as fast [``--rate``].
    start_offset_s
        Start this long after the log's first message (s) [``--start-offset``].
    duration_s
        Play at most this much log time from the start (s); None: to the end
        [``--playback-duration``].
    loop
        Start again at the end, until stopped [``--loop``].
    start_paused
        Begin paused; resume or step from the control [``--start-paused``].
    topics
        Only these topics (None: all) [``--topics``].
    exclude_topics
        Not these topics [``--exclude-topics``].
    delay_s
        Wait this long before each pass (s) [``--delay``].
    """

    rate: float = 1.0
    start_offset_s: float = 0.0
    duration_s: float | None = None
    loop: bool = False
    start_paused: bool = False
    topics: tuple[str, ...] | None = None
    exclude_topics: tuple[str, ...] = ()
    delay_s: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise InputError(f"--rate must be a positive number, got {self.rate}")
        if not (math.isfinite(self.start_offset_s) and self.start_offset_s >= 0):
            raise InputError(f"--start-offset must be ≥ 0 s, got {self.start_offset_s}")
        if self.duration_s is not None and not (
            math.isfinite(self.duration_s) and self.duration_s > 0
        ):
            raise InputError(f"--duration must be a positive time (s), got {self.duration_s}")
        if not (math.isfinite(self.delay_s) and self.delay_s >= 0):
            raise InputError(f"--delay must be ≥ 0 s, got {self.delay_s}")


class PlaybackControl:
    """Pause, resume, step and stop a :class:`Player`, from any thread.

    Parameters
    ----------
    paused
        Start paused.
    clock
        Monotonic clock (s).
    """

    def __init__(self, paused: bool = False, clock: Callable[[], float] = time.monotonic) -> None:
        self._cv = threading.Condition()
        self._clock = clock
        self._paused = paused
        self._paused_total = 0.0
        self._base = clock()
        self._pos = 0.0  # timeline position (s) while paused
        self._steps = 0
        self._quit = False
        self.listeners: list[Callable[[str], None]] = []
        """Called with ``"paused"``, ``"resumed"``, ``"step"`` or ``"quit"`` on each change."""

    # -- commands (any thread) -------------------------------------------------------------

    def pause(self) -> None:
        """Hold playback where it is."""
        with self._cv:
            if self._paused:
                return
            self._paused = True
            self._pos = self._clock() - self._base - self._paused_total
            self._cv.notify_all()
        self._tell("paused")

    def resume(self) -> None:
        """Go on from where the timeline stood (after the last message stepped, if any)."""
        with self._cv:
            if not self._paused:
                return
            self._paused = False
            self._paused_total = self._clock() - self._base - self._pos
            self._cv.notify_all()
        self._tell("resumed")

    def toggle(self) -> None:
        """Pause if playing, resume if paused (the space bar)."""
        if self.paused:
            self.resume()
        else:
            self.pause()

    def step(self) -> None:
        """While paused: publish the next message now (ignored while playing)."""
        with self._cv:
            if not self._paused:
                return
            self._steps += 1
            self._cv.notify_all()
        self._tell("step")

    def quit(self) -> None:
        """Stop playback (the current pass ends; no further loop)."""
        with self._cv:
            self._quit = True
            self._cv.notify_all()
        self._tell("quit")

    @property
    def paused(self) -> bool:
        with self._cv:
            return self._paused

    @property
    def stopped(self) -> bool:
        with self._cv:
            return self._quit

    @property
    def pass_start(self) -> float:
        """Clock time (s) at which the current pass started (its time 0 before any pause)."""
        with self._cv:
            return self._base

    # -- the player's side ------------------------------------------------------------------

    def restart(self) -> None:
        """A new pass: its time 0 is now (a pause in effect stays in effect)."""
        with self._cv:
            now = self._clock()
            self._base = now
            self._paused_total = 0.0
            self._pos = 0.0

    def wait(self, offset_s: float) -> bool:
        """Block until ``offset_s`` (s of wall time) after the pass start, pauses excluded.

        Returns False if playback was stopped. While paused, returns on each :meth:`step`.
        """
        with self._cv:
            while True:
                if self._quit:
                    return False
                if self._paused:
                    if self._steps:
                        self._steps -= 1
                        self._pos = max(self._pos, offset_s)
                        return True
                    self._cv.wait()
                    continue
                due = self._base + self._paused_total + offset_s
                left = due - self._clock()
                if left <= 0:
                    return True
                self._cv.wait(left)

    def lateness(self, offset_s: float) -> float | None:
        """How long after its due time (s) a message at ``offset_s`` is now; None if paused."""
        with self._cv:
            if self._paused:
                return None
            return self._clock() - (self._base + self._paused_total + offset_s)

    def sleep(self, seconds: float) -> bool:
        """Sleep ``seconds`` unless stopped (False); pauses do not extend it."""
        end = self._clock() + seconds
        with self._cv:
            while not self._quit:
                left = end - self._clock()
                if left <= 0:
                    return True
                self._cv.wait(left)
        return False

    def _tell(self, what: str) -> None:
        for f in list(self.listeners):
            f(what)


@dataclass
class PlayReport:
    """What a :class:`Player` published."""

    published: dict[str, int] = field(default_factory=dict)
    passes: int = 0
    wall_s: float = 0.0
    log_span_s: float = 0.0
    """Log time covered by the first pass, first to last message published (s)."""
    stopped: bool = False
    """Stopped from the control (``q``) before the end."""
    late_max_s: float = 0.0
    """Largest lateness of a publication against its due time (s), pauses excluded."""

    @property
    def total(self) -> int:
        return sum(self.published.values())

    def as_dict(self) -> dict[str, Any]:
        """The figures as a plain dict (for ``--json``)."""
        return dict(self.__dict__) | {"total": self.total}


def in_time_order(
    messages: Iterable[LogMessage], window_ns: int = _REORDER_NS, max_items: int = _REORDER_MAX
) -> Iterator[LogMessage]:
    """``messages`` sorted by ``log_time`` through a bounded window (stable for equal times).

    A message more than ``window_ns`` behind the newest seen (or pushed out by ``max_items``)
    comes out as soon as it is read, i.e. late rather than never.
    """
    heap: list[tuple[int, int, LogMessage]] = []
    seq = itertools.count()
    newest = -1
    for m in messages:
        newest = max(newest, m.log_time)
        heapq.heappush(heap, (m.log_time, next(seq), m))
        while heap and (len(heap) > max_items or newest - heap[0][0] > window_ns):
            yield heapq.heappop(heap)[2]
    while heap:
        yield heapq.heappop(heap)[2]


class Player:
    """Plays a log through ``publish`` with its recorded timing.

    Parameters
    ----------
    reader
        An opened log.
    publish
        Called with each :class:`LogMessage` when it is due.
    options
        Rate, window, topics, looping.
    control
        Pause/step/stop; a new one (paused if ``options.start_paused``) if None.
    on_message
        Called after each publication with (message, seconds of log time into the pass).
    clock
        Monotonic clock (s).

    Raises
    ------
    InputError
        Unknown topics, a window outside the log, a selection without messages.
    """

    def __init__(
        self,
        reader: LogReader,
        publish: Callable[[LogMessage], None],
        options: PlayOptions | None = None,
        *,
        control: PlaybackControl | None = None,
        on_message: Callable[[LogMessage, float], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.reader = reader
        self.publish = publish
        self.options = options or PlayOptions()
        opts = self.options
        self.control = control or PlaybackControl(paused=opts.start_paused, clock=clock)
        self.on_message = on_message
        self._clock = clock
        self.topics = select_topics(reader, opts.topics, opts.exclude_topics)
        end = None if opts.duration_s is None else opts.start_offset_s + opts.duration_s
        start = opts.start_offset_s or None
        self.start_ns, self.end_ns = time_window(reader, start, end)
        span = reader.time_span()
        if span is None:
            raise InputError(f"{reader.path} holds no messages: nothing to play")
        if self.start_ns is None:
            self.start_ns = span[0]
        last = span[1] if self.end_ns is None else min(self.end_ns, span[1])
        self.window_s = max(0.0, (last - self.start_ns) / 1e9)
        """Log time the selection spans (s)."""

    def run(self) -> PlayReport:
        """Play (every pass when looping) until the end or :meth:`PlaybackControl.quit`."""
        rep = PlayReport(published=dict.fromkeys(self.topics, 0))
        ctl = self.control
        t0 = self._clock()
        while True:
            if self.options.delay_s and not ctl.sleep(self.options.delay_s):
                break
            n = self._pass(rep)
            rep.passes += 1
            if ctl.stopped or not self.options.loop or n == 0:
                break
        rep.stopped = ctl.stopped
        rep.wall_s = self._clock() - t0
        return rep

    def _pass(self, rep: PlayReport) -> int:
        ctl = self.control
        rate = self.options.rate
        base = self.start_ns
        ctl.restart()
        count = 0
        first = last = None
        msgs = self.reader.messages(self.topics, self.start_ns, self.end_ns)
        for m in in_time_order(msgs):
            offset = (m.log_time - base) / 1e9
            if not ctl.wait(offset / rate):
                break
            late = ctl.lateness(offset / rate)
            if late is not None and late > rep.late_max_s:
                rep.late_max_s = late
            self.publish(m)
            count += 1
            rep.published[m.topic] = rep.published.get(m.topic, 0) + 1
            first = m.log_time if first is None else first
            last = m.log_time
            if self.on_message is not None:
                self.on_message(m, offset)
        if rep.passes == 0 and first is not None and last is not None:
            rep.log_span_s = (last - first) / 1e9
        return count


def select_topics(
    reader: LogReader, topics: Sequence[str] | None, exclude: Sequence[str] = ()
) -> list[str]:
    """The topics to play: ``topics`` (default all of the log's) less ``exclude``.

    Raises
    ------
    UnknownTopicError
        A name in ``topics`` or ``exclude`` that the log does not have.
    InputError
        Nothing left to play.
    """
    known = reader.topics
    for group in (topics or (), exclude):
        unknown = set(group) - set(known)
        if unknown:
            raise UnknownTopicError(unknown, known)
    chosen = [t for t in (topics or known) if t not in set(exclude)]
    if not chosen:
        raise InputError("no topic left to play after --topics/--exclude-topics")
    return list(dict.fromkeys(chosen))


@contextmanager
def zenoh_publisher(
    session: Any, run_id: str, topics: Sequence[str]
) -> Iterator[tuple[Callable[[LogMessage], None], dict[str, Any]]]:
    """``publish(message)`` putting each message on its replay key, and the publishers.

    Parameters
    ----------
    session
        An open Zenoh session.
    run_id
        The recorded run's id (the keys are ``rths_replay/<run_id>/log/<name>``).
    topics
        The MCAP topics that will be published.
    """
    import zenoh

    try:
        keys = Keys.replay(run_id)
    except InvalidRunIdError as exc:
        raise InputError(f"the log's run id cannot name replay keys: {exc}") from None
    pubs: dict[str, Any] = {}
    try:
        for t in topics:
            try:
                key = keys.log(t)
            except ValueError as exc:
                raise InputError(str(exc)) from None
            pubs[t] = session.declare_publisher(
                key,
                encoding=zenoh.Encoding.APPLICATION_JSON,
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
        pack = LOG_TIME.pack

        def publish(m: LogMessage) -> None:
            pubs[m.topic].put(m.data, attachment=pack(m.log_time))

        yield publish, pubs
    finally:
        for p in pubs.values():
            p.undeclare()


def wait_for_subscribers(
    pubs: dict[str, Any], timeout_s: float, control: PlaybackControl | None = None
) -> bool:
    """Wait until every publisher has a matching subscriber, or ``timeout_s`` (s) passes."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if control is not None and control.stopped:
            return False
        if all(p.matching_status.matching for p in pubs.values()):
            return True
        time.sleep(0.02)
    return all(p.matching_status.matching for p in pubs.values())


def keyboard(control: PlaybackControl) -> AbstractContextManager[bool]:
    """While active, keys on a terminal's stdin drive ``control``: space, ``s``, ``q``.

    Yields True if keys are read (stdin is a TTY), False otherwise (nothing is done).
    """
    return _keyboard(control)


@contextmanager
def _keyboard(control: PlaybackControl) -> Iterator[bool]:
    import os
    import select
    import sys

    stdin = sys.stdin
    try:
        tty_in = stdin is not None and stdin.isatty()
    except (AttributeError, ValueError):
        tty_in = False
    if not tty_in:
        yield False
        return
    import termios
    import tty

    fd = stdin.fileno()
    old = termios.tcgetattr(fd)
    stop = threading.Event()

    def read_keys() -> None:
        while not stop.is_set() and not control.stopped:
            r, _, _ = select.select([fd], [], [], 0.1)
            if not r:
                continue
            ch = os.read(fd, 1).decode(errors="ignore")
            if ch == " ":
                control.toggle()
            elif ch in ("s", "S"):
                control.step()
            elif ch in ("q", "Q", "\x03"):
                control.quit()

    tty.setcbreak(fd)
    thread = threading.Thread(target=read_keys, name="rths-replay-keys", daemon=True)
    thread.start()
    try:
        yield True
    finally:
        stop.set()
        thread.join(0.5)
        termios.tcsetattr(fd, termios.TCSADRAIN, old)
