"""Log records: JSON round trip, missing fields, non-finite values, golden stringify."""

from __future__ import annotations

import json
import math

import pytest

from messages.codes import CommandAction, Reason
from messages.definitions import Command, ControllerOutput, NumericalOutput, RigOutput
from messages.records import (
    EventRecord,
    StepRecord,
    record_from_dict,
    record_from_json,
    record_to_dict,
    record_to_json,
    step_record,
)
from messages.serialization import stringify
from messages.wire import decode, encode

STEP = StepRecord(
    step=7, t=0.014, tick_ns=123, deadline_miss=False, held=False, consecutive_misses=0,
    f_ss_applied=-12.5, u_ss=1.25e-3, a_body=0.1 + 0.2, f_ss=-12.5, lat_step_us=401.25,
)  # fmt: skip


def test_json_round_trip_is_exact() -> None:
    back = record_from_json(StepRecord, record_to_json(STEP))
    assert back == STEP
    assert back.a_body == 0.1 + 0.2  # repr round-trips floats exactly


def test_none_fields_left_out_and_unknown_keys_ignored() -> None:
    d = json.loads(record_to_json(STEP))
    assert "x_m" not in d and d["u_ss"] == 1.25e-3
    d["from_the_future"] = 1
    assert record_from_dict(StepRecord, d) == STEP
    assert record_to_dict(STEP)["step"] == 7


def test_missing_required_field() -> None:
    d = json.loads(record_to_json(STEP))
    del d["tick_ns"]
    with pytest.raises(ValueError, match="tick_ns"):
        record_from_dict(StepRecord, d)
    with pytest.raises(ValueError, match="object"):
        record_from_json(StepRecord, b"[1]")


def test_non_finite_becomes_null() -> None:
    rec = EventRecord(
        mono_ns=1, node="rig", severity="FAULT", reason="NON_FINITE", code=34,
        message="nan", value=math.nan,
    )  # fmt: skip
    d = json.loads(record_to_json(rec))  # strict JSON: no NaN token
    assert d["value"] is None
    assert b"NaN" not in record_to_json(rec)


def test_stringify_golden() -> None:
    start = Command(CommandAction.START, Reason.NONE, 0.25)
    res = decode(encode(start, "golden", step=1, send_ns=42), "golden")
    assert stringify(res, indent=None) == (
        '{"header": {"version": 1, "type": "COMMAND", "run_tag": "'
        + res.header.run_tag.hex()
        + '", "step": 1, "send_ns": 42}, "msg": {"type": "COMMAND", "action": "START", '
        '"reason": "NONE", "ramp_s": 0.25}}'
    )
    cmd = Command(CommandAction.SHUTDOWN, Reason.COMPLETED, math.inf)
    assert json.loads(stringify(cmd)) == {
        "type": "COMMAND",
        "action": "SHUTDOWN",
        "reason": "COMPLETED",
        "ramp_s": "Infinity",
    }
    rej = decode(b"abc")
    assert json.loads(stringify(rej)) == {
        "rejection": "TRUNCATED",
        "detail": "3 bytes, header needs 26",
        "step": None,
    }
    assert json.loads(stringify(STEP))["topic"] == "/rths/step"


def test_step_record_from_decoded_messages() -> None:
    def dec(msg: object, send_ns: int) -> object:
        res = decode(encode(msg, "r", 9, send_ns), "r")  # type: ignore[arg-type]
        assert not hasattr(res, "reason")
        return res.header.send_ns, res.msg  # type: ignore[union-attr]

    num = dec(
        NumericalOutput(1e-3, 0.2, 0.01, -0.02, 3e-4, 50.0, 40.0, 2.0, 0.0, 10**9, 0, 0),
        1_000_150_000,
    )
    ctl = dec(ControllerOutput(1e-3, 0.03, 1.1e-3, 1.0, 0.02, 2e-4, 0.01, -0.02, 9.0, 1),
              1_000_260_500)  # fmt: skip
    rig = dec(RigOutput(75.0, 1.0, 0.9, 0.9e-3, 0.02, 5.0, 3), 1_000_300_000)
    rec = step_record(
        step=9, t=0.018, tick_ns=1_000_000_000, deadline_miss=False,
        consecutive_misses=0, f_ss_applied=75.0, numerical=num, controller=ctl, rig=rig,
        rig_received_ns=1_000_420_000, force_latency_us=410.0,
    )  # fmt: skip
    assert rec.lat_numerical_us == 150.0 and rec.lat_controller_us == 110.5
    assert rec.lat_rig_us == 39.5 and rec.lat_return_us == 120.0 and rec.lat_step_us == 420.0
    assert (rec.u_ss, rec.x_m, rec.f_ss, rec.rig_flags, rec.a1) == (1e-3, 0.9e-3, 75.0, 3, 0.02)
    assert rec.compute_numerical_us == 40.0 and rec.compute_rig_us == 5.0
    assert rec.wake_late_us == 2.0 and rec.force_latency_us == 410.0 and rec.missing is None
    missed = step_record(
        step=10, t=0.02, tick_ns=1_002_000_000, deadline_miss=True,
        consecutive_misses=1, f_ss_applied=75.0, numerical=num, controller=None, rig=None,
        rig_received_ns=None, missing=("controller", "rig"),
    )  # fmt: skip
    assert missed.u_ss == 1e-3 and missed.x_m is None and missed.f_ss is None
    assert missed.lat_controller_us is None and missed.lat_step_us is None
    assert missed.held and missed.missing == "controller,rig"
