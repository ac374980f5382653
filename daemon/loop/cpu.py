"""The machine's CPU time over a run: how busy the run kept it, and what its hypervisor took.

On a virtual machine, *steal* is time a virtual CPU wanted to run while the host ran something
else: another guest, or the host's own wake-up of a halted virtual CPU (a halted vCPU woken by
a timer or a packet is runnable, and stolen from, until the host schedules it). A run whose
misses come with a large steal share lost them to its host, not to its own code. Linux reports
both in the first line of ``/proc/stat``; elsewhere there is nothing to read.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

__all__ = [
    "PROC_STAT",
    "STEAL_NOTABLE_PCT",
    "CpuShare",
    "CpuTimes",
    "cpu_times",
    "describe",
    "parse_cpu_line",
    "share_between",
]

PROC_STAT = Path("/proc/stat")

STEAL_NOTABLE_PCT = 2.0
"""A steal share (%) worth pointing out: on a virtual machine with host cores to itself it
stays near 0."""


class CpuShare(NamedTuple):
    """Shares of all cores' time over an interval (%)."""

    busy_pct: float
    """Not idle (user, nice, system, irq, softirq), of the whole time."""
    steal_pct: float
    """Taken by the hypervisor while a virtual CPU wanted to run, of the whole time."""

    def as_dict(self) -> dict[str, float]:
        return {"busy_pct": self.busy_pct, "steal_pct": self.steal_pct}


class CpuTimes(NamedTuple):
    """The machine's CPU time so far, all cores together (clock ticks)."""

    total: int
    """Every state: user, nice, system, idle, iowait, irq, softirq, steal."""
    idle: int
    """Idle and iowait."""
    steal: int
    """Stolen (see the module docstring)."""

    def share_since(self, before: CpuTimes) -> CpuShare | None:
        """The busy and stolen shares between ``before`` and this reading; None if no tick
        passed between them."""
        dt = self.total - before.total
        if dt <= 0:
            return None
        stolen = self.steal - before.steal
        busy = dt - (self.idle - before.idle) - stolen
        return CpuShare(round(100.0 * busy / dt, 1), round(100.0 * stolen / dt, 1))


def parse_cpu_line(line: str) -> CpuTimes | None:
    """The :class:`CpuTimes` of ``/proc/stat``'s aggregate ``cpu`` line; None if it is not one.

    A kernel that lists fewer than the eight states (before steal was counted) had none of the
    missing ones.
    """
    fields = line.split()
    if len(fields) < 5 or fields[0] != "cpu":
        return None
    try:
        ticks = [int(x) for x in fields[1:9]]
    except ValueError:
        return None
    ticks += [0] * (8 - len(ticks))
    return CpuTimes(sum(ticks), ticks[3] + ticks[4], ticks[7])


def cpu_times(stat: Path = PROC_STAT) -> CpuTimes | None:
    """This machine's :class:`CpuTimes` now; None where ``stat`` cannot be read or parsed."""
    try:
        with stat.open(encoding="ascii") as f:
            return parse_cpu_line(f.readline())
    except (OSError, UnicodeDecodeError):
        return None


def share_between(before: CpuTimes | None, after: CpuTimes | None) -> CpuShare | None:
    """The shares between two readings; None if either could not be read or no tick passed."""
    return None if before is None or after is None else after.share_since(before)


def describe(busy_pct: float, steal_pct: float) -> str:
    """The shares as the run summary and ``rths inspect`` print them."""
    return (
        f"{busy_pct:g} % busy, {steal_pct:g} % stolen by the hypervisor (all cores, while the "
        "clock ran)"
    )
