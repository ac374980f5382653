"""Step records as float columns in batches, record field kinds, and the time window."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from daemon.errors import InputError
from daemon.log.columns import (
    FIELDS,
    SIGNALS,
    TIMING,
    check_step_fields,
    sim_time_window,
    step_batches,
    time_window,
    topic_fields,
)
from daemon.log.reader import LogReader, TimeRangeError
from messages.records import EVENT_TOPIC, STATUS_TOPIC, STEP_TOPIC


def test_field_kinds_follow_the_records() -> None:
    step = FIELDS[STEP_TOPIC]
    assert step["step"].kind == "int" and step["tick_ns"].kind == "int"
    assert step["deadline_miss"].kind == "bool" and step["u_ss"].kind == "float"
    assert step["u_ss"].unit == "m" and step["f_ss"].unit == "N" and step["u_ss"].optional
    assert not step["step"].optional
    assert FIELDS[STATUS_TOPIC]["by_reason"].kind == "json"
    assert "u_ss" in SIGNALS and "t" not in SIGNALS and "lat_step_us" not in SIGNALS
    assert "lat_step_us" in TIMING and "tick_ns" in TIMING and not set(SIGNALS) & set(TIMING)
    union = topic_fields([STEP_TOPIC, EVENT_TOPIC])
    assert list(union)[: len(step)] == list(step)  # step fields first, in record order
    assert union["message"].kind == "str" and union["step"].kind == "int"
    with pytest.raises(InputError, match="not an rths record topic"):
        topic_fields(["/imu"])
    with pytest.raises(InputError, match="unknown step signal 'nope'"):
        check_step_fields(["u_ss", "nope"])


def test_batches_match_the_records(make_log) -> None:
    path = make_log(1000, misses=frozenset({7, 500}))
    reader = LogReader(path)
    names = ("u_ss", "f_ss", "deadline_miss", "a0")
    batches = list(step_batches(reader, names, batch=300))
    assert [len(b) for b in batches] == [300, 300, 300, 100]
    steps = np.concatenate([b.step for b in batches])
    np.testing.assert_array_equal(steps, np.arange(1000))
    v = np.concatenate([b.values for b in batches])
    recs = {r.step: r for r in reader.steps()}
    for k in (0, 1, 7, 299, 300, 500, 999):
        r = recs[k]
        assert v[k, 0] == r.u_ss and v[k, 3] == r.a0
        assert v[k, 2] == float(r.deadline_miss)
        if r.f_ss is None:
            assert math.isnan(v[k, 1]) and k in (7, 500)
        else:
            assert v[k, 1] == r.f_ss
    assert batches[1].column("u_ss")[0] == recs[300].u_ss
    lt = np.concatenate([b.log_time for b in batches])
    assert (np.diff(lt) > 0).all()


def test_time_window(make_log) -> None:
    reader = LogReader(make_log(500))
    lo, hi = reader.time_span()
    assert time_window(reader, None, None) == (None, None)
    s, e = time_window(reader, 0.1, 0.2)
    assert s == lo + 100_000_000 and e == lo + 200_000_000
    n = sum(len(b) for b in step_batches(reader, ["u_ss"], start_ns=s, end_ns=e))
    assert n == 51  # steps 50 … 100 at 2 ms, both ends included
    for bad, match in (
        ((-1.0, None), "≥ 0 s"),
        ((0.3, 0.2), "end 0.2 s is before start 0.3 s"),
        ((5.0, None), "outside the log, which lasts 1.000 s"),
        ((float("nan"), None), "finite"),
    ):
        with pytest.raises(TimeRangeError, match=match):
            time_window(reader, *bad)
    assert hi - lo == 1_000_000_000  # the closing interlock event, at n·dt


def test_sim_time_window_selects_by_the_steps_t(write_log, fake_steps) -> None:
    from messages.records import EventRecord

    steps = fake_steps(1000)[500:]  # the log starts at t = 1 s: sim time ≠ time since start
    ev = EventRecord(0, "rig", "WARNING", "NONE", 0, "x", step=550)
    reader = LogReader(write_log("late.mcap", steps, events=[ev]))
    lo, hi = sim_time_window(reader, 1.0, 1.2)
    got = [json.loads(m.data) for m in reader.messages(None, lo, hi)]
    ks = [d["step"] for d in got if "t" in d]
    assert ks == list(range(500, 601))  # t = 1.000 … 1.200 s
    assert any(d.get("message") == "x" for d in got)  # the event inside the window
    assert sim_time_window(reader, None, None) == (None, None)
    lo, hi = sim_time_window(reader, 1.5, None)
    assert hi is None and next(reader.steps(lo, hi)).step == 750
    with pytest.raises(TimeRangeError, match="its first step is at t = 1 s"):
        sim_time_window(reader, 0.0, 0.5)
    with pytest.raises(TimeRangeError, match=r"its last step is at t = 1\.998 s"):
        sim_time_window(reader, 2.5, None)
    with pytest.raises(TimeRangeError, match="≥ 0 s from the run's start"):
        sim_time_window(reader, -1.0, None)
    batches = list(step_batches(reader, ("u_ss",), start_s=1.1, end_s=1.104))
    assert [int(k) for b in batches for k in b.step] == [550, 551, 552]
