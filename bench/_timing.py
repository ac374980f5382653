"""Per-step timing summaries shared by the bench scripts (imported as ``bench/`` is on sys.path
when a script runs as ``python bench/NAME.py``)."""

from __future__ import annotations

import numpy as np

__all__ = ["latency_stats"]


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
