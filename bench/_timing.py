"""Per-step timing summaries shared by the bench scripts (imported as ``bench/`` is on sys.path
when a script runs as ``python bench/NAME.py``)."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

__all__ = ["CpuTimes", "cpu_times", "latency_stats"]


def latency_stats(ns: np.ndarray, digits: int = 1) -> dict[str, float]:
    """p50 / p99 / p99.9 / max / mean of durations ``ns`` (ns), in µs rounded to ``digits``."""
    us = ns / 1e3
    return {
        "p50_us": round(float(np.percentile(us, 50)), digits),
        "p99_us": round(float(np.percentile(us, 99)), digits),
        "p99_9_us": round(float(np.percentile(us, 99.9)), digits),
        "max_us": round(float(us.max()), digits),
        "mean_us": round(float(us.mean()), digits),
    }


class CpuTimes(NamedTuple):
    """The machine's CPU time so far, all cores together (clock ticks, ``/proc/stat``)."""

    total: int
    """Every state: user, nice, system, idle, iowait, irq, softirq, steal."""
    idle: int
    """Idle and iowait."""
    steal: int
    """Time the hypervisor ran something else while a virtual CPU of ours wanted to run."""

    def share_since(self, before: CpuTimes) -> dict[str, float | None]:
        """Busy and stolen shares (%) of the CPU time between ``before`` and this reading."""
        dt = self.total - before.total
        if dt <= 0:
            return {"busy_pct": None, "steal_pct": None}
        busy = dt - (self.idle - before.idle)
        return {
            "busy_pct": round(100.0 * busy / dt, 1),
            "steal_pct": round(100.0 * (self.steal - before.steal) / dt, 1),
        }


def cpu_times(stat: Path = Path("/proc/stat")) -> CpuTimes | None:
    """This machine's :class:`CpuTimes` now; None where ``/proc/stat`` is not there."""
    try:
        with stat.open(encoding="ascii") as f:
            fields = f.readline().split()
    except OSError:
        return None
    if not fields or fields[0] != "cpu":
        return None
    ticks = [int(x) for x in fields[1:9]]
    ticks += [0] * (8 - len(ticks))  # a kernel without the later columns: none of that time
    idle, steal = ticks[3] + ticks[4], ticks[7]
    return CpuTimes(sum(ticks), idle, steal)
