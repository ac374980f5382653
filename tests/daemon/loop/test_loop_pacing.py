"""The pacing clock: absolute grid, sleep then spin, late wake-ups skip whole slots."""

import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable

import pytest

from daemon.loop.pacing import Pacer, spin_yield


class FakeClock:
    """A monotonic clock (ns) that advances only when the pacer sleeps (or a test says so)."""

    def __init__(self) -> None:
        self.now = 0
        self.sleeps: list[float] = []
        self.turns = 0

    def clock(self) -> int:
        return self.now

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.now += int(s * 1e9)

    def turn(self) -> None:
        """One turn of the spin: 1 µs."""
        self.turns += 1
        self.now += 1_000


def test_slots_on_an_absolute_grid_without_drift() -> None:
    fc = FakeClock()
    p = Pacer(2_000_000, 300_000, fc.clock, fc.sleep, fc.turn)
    p.start(t0_ns=5_000_000)
    for n in range(5):
        slot = p.wait()
        assert slot.index == n and slot.skipped == 0
        assert slot.planned_ns == 5_000_000 + n * 2_000_000
        assert 0 <= slot.late_ns < 2_000  # spins to the slot, within one 1 µs tick of it
        fc.now += 700_000  # work done in the slot does not shift the grid
    # one long sleep to 300 µs before each slot, then short spins
    assert any(abs(s - 1.0e-3) < 2e-6 for s in fc.sleeps)  # 1.3 ms left − 0.3 ms of spin
    assert 0 not in fc.sleeps  # the spin arms no timer: its turns are not sleeps
    assert fc.turns >= 5 * 290  # ~300 turns of 1 µs before each of the five slots


def test_a_late_wake_up_skips_the_passed_slots_and_counts_them() -> None:
    fc = FakeClock()
    p = Pacer(2_000_000, 0, fc.clock, fc.sleep, fc.turn)
    p.start(t0_ns=0)
    assert p.wait().index == 0
    fc.now = 7_300_000  # a 7 ms stall: slots 1, 2, 3 have passed, slot 3 started 1.3 ms ago
    slot = p.wait()
    assert (slot.index, slot.skipped) == (3, 2)
    assert slot.late_ns == 1_300_000
    assert p.skipped_total == 2
    assert p.wait().index == 4  # back on the grid


def test_bad_arguments() -> None:
    with pytest.raises(ValueError):
        Pacer(0)
    with pytest.raises(ValueError):
        Pacer(1000, -1)


def test_an_ordinary_threads_turn_sleeps() -> None:
    turn = spin_yield()  # pytest's thread is an ordinary one
    assert turn is not getattr(os, "sched_yield", None)  # that hands a busy core over
    assert callable(turn) and turn() is None  # time.sleep(0): the core given away a moment


def _in_a_fifo_thread(fn: Callable[[], object], policy: int | None = None) -> object:
    """``fn()`` in a new thread under SCHED_FIFO (``policy``: with its flags); skip if refused.

    Only that thread's policy changes: the test's own thread stays as it was.
    """
    seen: list[object] = []
    refused: list[bool] = []

    def fifo() -> None:
        try:
            os.sched_setscheduler(0, policy or os.SCHED_FIFO, os.sched_param(1))
        except (AttributeError, OSError):
            refused.append(True)
            return
        seen.append(fn())

    t = threading.Thread(target=fifo)
    t.start()
    t.join()
    if refused:
        pytest.skip("SCHED_FIFO not permitted here")
    assert seen, "fn raised in the SCHED_FIFO thread"
    return seen[0]


@pytest.mark.parametrize("reset_on_fork", [False, True], ids=["fifo", "fifo|reset_on_fork"])
def test_a_fifo_threads_spin_turn_is_sched_yield(reset_on_fork: bool) -> None:
    policy = os.SCHED_FIFO | (getattr(os, "SCHED_RESET_ON_FORK", 0) if reset_on_fork else 0)
    assert _in_a_fifo_thread(spin_yield, policy) is os.sched_yield


@pytest.mark.parametrize("releases", [True, False], ids=["spin_yield", "a turn that holds it"])
def test_a_thread_takes_its_input_while_the_clock_spins(releases: bool) -> None:
    """The spin releases the GIL each turn: a reader thread is not held to the end of it."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    got: list[int] = []

    def reader() -> None:
        rx.recv(16)
        got.append(time.monotonic_ns())

    old = sys.getswitchinterval()
    sys.setswitchinterval(5.0)  # no forced GIL hand-over within the spin
    t = threading.Thread(target=reader)
    t.start()
    try:
        p = Pacer(1_500_000_000, 1_500_000_000, yield_=None if releases else (lambda: None))
        p.start()
        # another process sends while this one spins the whole 1.5 s to slot 0
        code = (
            "import socket; socket.socket(socket.AF_INET, socket.SOCK_DGRAM)"
            f".sendto(b'x', {rx.getsockname()!r})"
        )
        child = subprocess.Popen([sys.executable, "-c", code])
        slot = p.wait()
        t.join(5.0)
        child.wait(5.0)
    finally:
        sys.setswitchinterval(old)
        rx.close()
    assert got
    if releases:
        assert got[0] < slot.woke_ns - 500_000_000  # taken as it came, not at the spin's end
    else:
        assert got[0] >= slot.woke_ns  # the control: held until the spin ended


def test_the_spin_is_the_policy_of_the_thread_that_starts_the_pacer() -> None:
    """Built before the thread's RT settings (as a benchmark may), started after them."""
    p = Pacer(2_000_000)  # built here, by an ordinary thread

    def start() -> object:
        p.start()
        return p._turn

    assert _in_a_fifo_thread(start) is os.sched_yield
