"""The supervisor's clock: slots on an absolute grid, sleep then spin, missed slots skipped.

Slot n starts at ``t0 + n·period`` (``time.monotonic_ns``). :meth:`Pacer.wait` sleeps until
``spin`` before the next slot, then spins on the clock to its start, releasing the GIL each
turn (:func:`spin_yield`). A wake-up more than a whole period late skips the slots that have
passed, as ros2_control's controller manager does, and reports how many: the grid never
drifts, and a stall is counted, not hidden.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from functools import partial
from typing import NamedTuple

__all__ = ["Pacer", "Slot", "spin_yield"]


def spin_yield() -> Callable[[], object]:
    """One turn of the calling thread's spin: each turn releases the GIL.

    A turn lets the process's other threads (the force reader, Zenoh's callbacks) take the GIL
    while the clock spins. Under SCHED_FIFO or SCHED_RR a turn is ``sched_yield()`` (~0.7 µs;
    it also lets a thread of the same priority run). ``time.sleep(0)`` arms a timer, a trap to
    the hypervisor on a VM: ~18 µs a turn under SCHED_FIFO, so the clock woke half a turn late.
    An ordinary thread's turn is still ``time.sleep(0)`` (~80 µs with its 50 µs timer slack):
    it gives the core away each turn, and the two spins measured in its place with the bundled
    defaults, a busy ``select()`` that waits for nothing and ``sleep(0)`` with a 1 ns timer
    slack, woke sooner but missed more deadlines in most alternating runs (README, Timing).
    """
    if hasattr(os, "sched_getscheduler"):
        # the policy as the kernel reports it carries SCHED_RESET_ON_FORK where it was set
        policy = os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0)
        if policy in (os.SCHED_FIFO, os.SCHED_RR):
            return os.sched_yield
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
        One turn of the spin; default :func:`spin_yield` of the thread that calls
        :meth:`start` (the one that waits), as its scheduling policy is then.
    """

    __slots__ = (
        "_clock",
        "_next",
        "_sleep",
        "_turn",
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
        self._yield = yield_
        self._turn: Callable[[], object] = partial(time.sleep, 0)  # chosen again by start()
        self.t0_ns = 0
        self._next = 0
        self.skipped_total = 0

    def start(self, t0_ns: int | None = None) -> None:
        """Put slot 0 at ``t0_ns`` (default: one period from now); the spin is the caller's."""
        self._turn = spin_yield() if self._yield is None else self._yield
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
        sleep, turn = self._sleep, self._turn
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
