"""The fields of the log's records as typed columns, and step records streamed in batches.

:data:`FIELDS` gives every record field's kind (``int``, ``float``, ``bool``, ``str``,
``json``), unit and description, read once from :mod:`messages.records`; the exporters and
the comparisons use it so a column's type is decided in one place. :func:`step_batches` reads
the ``/rths/step`` channel in fixed-size batches of float64 columns (a missing value is NaN),
so plotting, comparing and re-simulating a log of any length hold one batch at a time.

Two kinds of time range: :func:`sim_time_window` selects by simulation time, the step records'
``t`` (s from the run's start, what the figures' axes show; ``rths plot`` and ``rths export``),
:func:`time_window` by wall time since the log's first message (``rths replay``'s playback).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from daemon.errors import InputError
from daemon.log.reader import LogReader, TimeRangeError
from messages.records import RECORD_CLASSES, STEP_TOPIC

__all__ = [
    "FIELDS",
    "LOG_TIME",
    "SIGNALS",
    "STEP_FIELDS",
    "TIMING",
    "FieldInfo",
    "StepBatch",
    "check_step_fields",
    "sim_time_window",
    "step_batches",
    "time_window",
    "topic_fields",
]


@dataclass(frozen=True)
class FieldInfo:
    """One record field: its column kind, unit and description."""

    name: str
    kind: str
    """``int``, ``float``, ``bool``, ``str`` or ``json`` (a mapping, written as JSON text)."""
    unit: str
    doc: str
    optional: bool


def _kind(annotation: str) -> str:
    base = annotation.replace(" | None", "").strip()
    if base in ("int", "float", "bool", "str"):
        return base
    if base.startswith("dict"):
        return "json"
    raise TypeError(f"record field type {annotation!r} has no column kind")  # pragma: no cover


def _fields_of(cls: type) -> dict[str, FieldInfo]:
    out = {}
    for f in fields(cls):
        ann = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
        out[f.name] = FieldInfo(
            f.name, _kind(ann), f.metadata.get("unit", ""), f.metadata.get("doc", ""),
            "None" in ann,
        )  # fmt: skip
    return out


LOG_TIME = FieldInfo(
    "log_time_ns", "int", "ns", "MCAP log time of the message (wall clock, time.time_ns())", False
)
"""The column every export adds: when the message was logged."""
FIELDS: dict[str, dict[str, FieldInfo]] = {t: _fields_of(c) for t, c in RECORD_CLASSES.items()}
"""Topic → field name → :class:`FieldInfo`, in the record's field order."""
STEP_FIELDS: tuple[str, ...] = tuple(FIELDS[STEP_TOPIC])
"""Every field of a step record, in order."""
TIMING: tuple[str, ...] = tuple(n for n in STEP_FIELDS if n.endswith("_us") or n == "tick_ns")
"""Step fields that measure the loop's timing (they differ between any two runs)."""
SIGNALS: tuple[str, ...] = tuple(
    n for n in STEP_FIELDS if FIELDS[STEP_TOPIC][n].kind == "float" and n not in TIMING and n != "t"
)
"""Physical float signals of a step record (forces, displacements, ATS coefficients, ...)."""


def topic_fields(topics: Sequence[str]) -> dict[str, FieldInfo]:
    """The union of the fields of ``topics``, in record order; same-named fields must agree.

    Raises
    ------
    InputError
        A topic that is not an rths record topic.
    """
    out: dict[str, FieldInfo] = {}
    for t in topics:
        if t not in FIELDS:
            raise InputError(
                f"topic {t} is not an rths record topic ({', '.join(FIELDS)}): cannot tabulate it"
            )
        for name, info in FIELDS[t].items():
            prev = out.get(name)
            if prev is None:
                out[name] = info
            elif prev.kind != info.kind:  # pragma: no cover - a records.py design error
                raise TypeError(
                    f"field {name} is {prev.kind} in one record, {info.kind} in another"
                )
    return out


def check_step_fields(names: Iterable[str]) -> tuple[str, ...]:
    """``names`` if each is a step-record field that can be a float column, else InputError."""
    out = tuple(names)
    for n in out:
        info = FIELDS[STEP_TOPIC].get(n)
        if info is None:
            raise InputError(
                f"unknown step signal {n!r}; step records have {', '.join(STEP_FIELDS)}"
            )
        if info.kind not in ("int", "float", "bool"):  # pragma: no cover - all are numeric
            raise InputError(f"step field {n!r} is not numeric")
    return out


def time_window(
    reader: LogReader, start_s: float | None, end_s: float | None
) -> tuple[int | None, int | None]:
    """Turn seconds from the log's first message into an inclusive ``log_time`` range (ns).

    Parameters
    ----------
    reader
        An opened log.
    start_s, end_s
        Start and end (s) after the first message; None leaves that side open.

    Raises
    ------
    TimeRangeError
        A negative start, an end before the start, or a range outside the log (exit 2).
    """
    if start_s is None and end_s is None:
        return None, None
    _check_range(start_s, end_s, "the log start")
    span = reader.time_span()
    if span is None:
        raise TimeRangeError(f"{reader.path} holds no messages")
    lo, hi = span
    start_ns = None if start_s is None else lo + round(start_s * 1e9)
    end_ns = None if end_s is None else lo + round(end_s * 1e9)
    if (start_ns is not None and start_ns > hi) or (end_ns is not None and end_ns < lo):
        raise TimeRangeError(
            f"time range [{_s(start_s, 'start')}, {_s(end_s, 'end')}] s is outside the log, "
            f"which lasts {(hi - lo) / 1e9:.3f} s"
        )
    return start_ns, end_ns


def _check_range(start_s: float | None, end_s: float | None, origin: str) -> None:
    if start_s is not None and (start_s < 0 or not math.isfinite(start_s)):
        raise TimeRangeError(f"start {start_s} s: must be a finite time ≥ 0 s from {origin}")
    if end_s is not None and not math.isfinite(end_s):
        raise TimeRangeError(f"end {end_s} s: must be finite")
    if start_s is not None and end_s is not None and end_s < start_s:
        raise TimeRangeError(f"empty time range: end {end_s} s is before start {start_s} s")


def _s(v: float | None, open_side: str) -> str:
    return open_side if v is None else f"{v:g}"


def sim_time_window(
    reader: LogReader,
    start_s: float | None,
    end_s: float | None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[int | None, int | None]:
    """The inclusive ``log_time`` range (ns) of the step records whose simulation time ``t``
    lies in [start_s, end_s] (s from the run's start); None leaves that side open, so the
    events before the first step (or after the last) stay in an open-ended range.

    One pass over the step records up to ``end_s`` (they are logged in step order).

    Raises
    ------
    TimeRangeError
        A negative or non-finite start, an end before the start, or a range that holds no step
        (the message gives the run's first or last step time).
    """
    if start_s is None and end_s is None:
        return None, None
    _check_range(start_s, end_s, "the run's start")
    lo = hi = None
    t_first = t_last = None
    loads = json.loads
    for m in reader.messages([STEP_TOPIC], progress=progress):
        t = loads(m.data)["t"]
        t_first = t if t_first is None else t_first
        t_last = t
        if start_s is not None and t < start_s:
            continue
        if end_s is not None and t > end_s:
            break
        lo = m.log_time if lo is None else min(lo, m.log_time)
        hi = m.log_time if hi is None else max(hi, m.log_time)
    if lo is None or hi is None:
        where = f"[{_s(start_s, 'start')}, {_s(end_s, 'end')}] s"
        if t_first is None:
            raise TimeRangeError(f"{reader.path} holds no step records")
        if end_s is not None and t_last is not None and t_last > end_s:
            raise TimeRangeError(
                f"time range {where} is outside the log: its first step is at t = {t_first:g} s"
            )
        raise TimeRangeError(
            f"time range {where} is outside the log: its last step is at t = {t_last:g} s"
        )
    return (None if start_s is None else lo), (None if end_s is None else hi)


FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class StepBatch:
    """Consecutive step records of a log as columns.

    Attributes
    ----------
    step
        Step index k of each record (-), int64 (n,).
    log_time
        MCAP log time of each record (wall-clock ns), int64 (n,).
    values
        The requested fields as float64 (n, len(fields)): booleans as 0/1, a missing value NaN.
    fields
        Names of the columns of ``values``.
    """

    step: IntArray
    log_time: IntArray
    values: FloatArray
    fields: tuple[str, ...]

    def __len__(self) -> int:
        return int(self.step.shape[0])

    def column(self, name: str) -> FloatArray:
        """The column of field ``name``."""
        return self.values[:, self.fields.index(name)]


def step_batches(
    reader: LogReader,
    names: Sequence[str],
    *,
    start_ns: int | None = None,
    end_ns: int | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
    batch: int = 4096,
    progress: Callable[[int, int], None] | None = None,
) -> Iterator[StepBatch]:
    """Stream the step records of ``reader`` as :class:`StepBatch` es of ``batch`` rows.

    Parameters
    ----------
    reader
        An opened log.
    names
        Step fields to return as columns (:func:`check_step_fields`).
    start_ns, end_ns
        Inclusive ``log_time`` range (wall-clock ns).
    start_s, end_s
        Inclusive range of the records' simulation time ``t`` (s); the read stops at the
        first step after ``end_s``.
    batch
        Rows per batch (the last may be shorter).
    progress
        Called after each chunk with (bytes read, file size).
    """
    cols = check_step_fields(names)
    nan = math.nan
    loads = json.loads
    steps: list[int] = []
    times: list[int] = []
    rows: list[list[Any]] = []
    lo = -math.inf if start_s is None else start_s
    hi = math.inf if end_s is None else end_s
    for m in reader.messages([STEP_TOPIC], start_ns, end_ns, progress=progress):
        d = loads(m.data)
        t = d["t"]
        if t < lo:
            continue
        if t > hi:
            break
        get = d.get
        steps.append(d["step"])
        times.append(m.log_time)
        rows.append([nan if (v := get(c)) is None else v for c in cols])
        if len(rows) >= batch:
            yield _batch(steps, times, rows, cols)
            steps, times, rows = [], [], []
    if rows:
        yield _batch(steps, times, rows, cols)


def _batch(
    steps: list[int], times: list[int], rows: list[list[Any]], cols: tuple[str, ...]
) -> StepBatch:
    values = np.array(rows, dtype=np.float64) if cols else np.empty((len(steps), 0))
    return StepBatch(np.array(steps, dtype=np.int64), np.array(times, dtype=np.int64), values, cols)
