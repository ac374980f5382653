"""The supervisor's clock: slots on an absolute grid, sleep then spin, missed slots skipped.

Slot n starts at ``t0 + n·period`` (``time.monotonic_ns``). :meth:`Pacer.wait` sleeps until
``spin`` before the next slot, then spins on the clock to its start, releasing the GIL each
turn (:func:`spin_yield`, which also makes an ordinary thread's sleeps end on time). A wake-up
more than a whole period late skips the slots that have passed, as ros2_control's controller
manager does, and reports how many: the grid never drifts, and a stall is counted, not hidden.
"""

from __future__ import annotations

import ctypes
import os
import sys
import time
from collections.abc import Callable
from functools import partial
from typing import NamedTuple

__all__ = ["Pacer", "Slot", "spin_yield", "timer_slack_ns"]


_PR_SET_TIMERSLACK = 29
_PR_GET_TIMERSLACK = 30


def _prctl(option: int, arg: int = 0) -> int | None:
    """Linux ``prctl(option, arg)`` for the calling thread; None where there is none."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        rc = int(libc.prctl(option, ctypes.c_ulong(arg), 0, 0, 0))
    except (OSError, AttributeError):
        return None
    return None if rc < 0 else rc


def timer_slack_ns() -> int | None:
    """The calling thread's timer slack (ns): how late the kernel may end its sleeps."""
    return _prctl(_PR_GET_TIMERSLACK)


def spin_yield() -> Callable[[], object]:
    """Make the calling thread's spin, and return one turn of it: each turn releases the GIL.

    A turn lets the process's other threads (the force reader, Zenoh's callbacks) take the GIL
    while the clock spins. Under SCHED_FIFO or SCHED_RR a turn is ``sched_yield()`` (~0.7 µs;
    it also lets a thread of the same priority run). An ordinary thread's turn is
    ``time.sleep(0)``: it gives its core away each turn, which a busy spin would not, and the
    fair scheduler pays that back at the thread's next wake-up (the force reader's); a busy
    spin missed more deadlines with the bundled defaults. Its timer slack is set to 1 ns here
    (Linux), or every sleep of the thread, each turn included, ends up to 50 µs late: a turn
    cost ~80 µs with it, ~20 µs without (a timer armed is a trap to the hypervisor on a VM).
    """
    if hasattr(os, "sched_getscheduler"):
        # the policy as the kernel reports it carries SCHED_RESET_ON_FORK where it was set
        policy = os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0)
        if policy in (os.SCHED_FIFO, os.SCHED_RR):
            return os.sched_yield
    _prctl(_PR_SET_TIMERSLACK, 1)
    return partial(time.sleep, 0)


class Slot(NamedTuple):
    """One served slot of the grid."""

    index: int
    """Slot number n (-)."""
    planned_ns: int
    """Its planned start ``t0 + n·period`` (ns, monotonic)."""
    woke_ns: int
    """When the pacer returned (ns, monotonic)."""
    skipped: int
    """Slots skipped since the previous one (-): the pacer woke too late to serve them."""

    @property
    def late_ns(self) -> int:
        """Wake-up lateness against the planned start (ns)."""
        return self.woke_ns - self.planned_ns


class Pacer:
    """Absolute-deadline pacing.

    Parameters
    ----------
    period_ns
        Slot period (ns), positive.
    spin_ns
        Spin (instead of sleeping) for this long before each slot (ns).
    clock, sleep
        The clock (ns) and sleep (s) functions; injectable for tests.
    yield_
        One turn of the spin; default :func:`spin_yield` for the thread that builds the pacer
        (the one that waits on it).
    """

    __slots__ = (
        "_clock",
        "_next",
        "_sleep",
        "_yield",
        "period_ns",
        "skipped_total",
        "spin_ns",
        "t0_ns",
    )

    def __init__(
        self,
        period_ns: int,
        spin_ns: int = 300_000,
        clock: Callable[[], int] = time.monotonic_ns,
        sleep: Callable[[float], None] = time.sleep,
        yield_: Callable[[], object] | None = None,
    ) -> None:
        if period_ns <= 0:
            raise ValueError(f"period must be positive, got {period_ns} ns")
        if spin_ns < 0:
            raise ValueError(f"spin must not be negative, got {spin_ns} ns")
        self.period_ns = int(period_ns)
        self.spin_ns = int(spin_ns)
        self._clock = clock
        self._sleep = sleep
        self._yield = spin_yield() if yield_ is None else yield_
        self.t0_ns = 0
        self._next = 0
        self.skipped_total = 0

    def start(self, t0_ns: int | None = None) -> None:
        """Put slot 0 at ``t0_ns`` (default: one period from now)."""
        self.t0_ns = self._clock() + self.period_ns if t0_ns is None else int(t0_ns)
        self._next = 0
        self.skipped_total = 0

    def planned(self, n: int) -> int:
        """Planned start of slot n (ns)."""
        return self.t0_ns + n * self.period_ns

    def wait(self) -> Slot:
        """Wait for the next slot and return it (skipping slots a late wake-up passed)."""
        n = self._next
        target = self.t0_ns + n * self.period_ns
        clock = self._clock
        sleep, turn = self._sleep, self._yield
        spin = self.spin_ns
        now = clock()
        while now < target:
            rem = target - now
            if rem > spin:
                sleep((rem - spin) * 1e-9)
            else:
                turn()
            now = clock()
        skipped = 0
        behind = (now - target) // self.period_ns
        if behind > 0:
            skipped = int(behind)
            n += skipped
            target += skipped * self.period_ns
            self.skipped_total += skipped
        self._next = n + 1
        return Slot(n, target, now, skipped)
