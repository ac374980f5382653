"""JSON Schemas generated from the definitions: Foxglove-plottable, and matching real records."""

from __future__ import annotations

import json
from dataclasses import fields
from typing import Any

import pytest

from messages.definitions import MESSAGE_CLASSES, Command, NumericalOutput
from messages.records import (
    RECORD_CLASSES,
    EventRecord,
    StatusRecord,
    StepRecord,
    record_to_json,
)
from messages.schema import SCHEMA_DIALECT, json_schema, schema_bytes

ALL = [*MESSAGE_CLASSES.values(), *RECORD_CLASSES.values()]
_PY = {"number": (int, float), "integer": (int,), "boolean": (bool,), "string": (str,)}


def _check(instance: Any, schema: dict[str, Any]) -> None:
    """A minimal validator for the subset of JSON Schema these schemas use."""
    t = schema["type"]
    if t == "object":
        assert isinstance(instance, dict)
        for req in schema.get("required", []):
            assert req in instance, req
        props = schema.get("properties", {})
        for k, v in instance.items():
            sub = props.get(k, schema.get("additionalProperties"))
            assert sub is not None, k
            _check(v, sub)
        return
    assert isinstance(instance, _PY[t]), (instance, t)
    if t in ("number", "integer"):
        assert not isinstance(instance, bool)
    if "enum" in schema:
        assert instance in schema["enum"]


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.__name__)
def test_schema_shape(cls: type) -> None:
    s = json_schema(cls)
    assert s["$schema"] == SCHEMA_DIALECT and s["type"] == "object"
    assert list(s["properties"]) == [f.name for f in fields(cls)]
    assert all(p["description"] for p in s["properties"].values())
    assert json.loads(schema_bytes(cls)) == s


def test_units_and_number_types() -> None:
    p = json_schema(NumericalOutput)["properties"]
    assert p["u_ss"] == {"type": "number", "description": p["u_ss"]["description"]}
    assert p["u_ss"]["description"].endswith("[m]")
    assert p["a_body"]["description"].endswith("[m/s^2]")
    c = json_schema(Command)["properties"]
    assert c["action"]["type"] == "integer" and c["action"]["enum"] == [1, 2, 3]
    assert "1 SAFE_STOP" in c["action"]["description"]


def test_step_record_optional_fields_not_required() -> None:
    s = json_schema(StepRecord)
    assert "f_ss" not in s["required"] and "step" in s["required"]
    assert s["properties"]["f_ss"]["type"] == "number"
    assert s["properties"]["deadline_miss"]["type"] == "boolean"
    assert s["properties"]["lat_step_us"]["description"].endswith("[us]")
    assert s["title"] == "rths.StepRecord"


def test_records_validate_against_their_schemas() -> None:
    full = StepRecord(
        step=3, t=0.006, tick_ns=10, deadline_miss=False, held=False, consecutive_misses=0,
        f_ss_applied=12.5, u_ss=1e-3, f_ss=12.5, rig_flags=3, lat_step_us=410.5,
    )  # fmt: skip
    missed = StepRecord(
        step=4, t=0.008, tick_ns=11, deadline_miss=True, held=True, consecutive_misses=1,
        f_ss_applied=12.5,
    )  # fmt: skip
    ev = EventRecord(
        mono_ns=5, node="rig", severity="INTERLOCK", reason="INTERLOCK_STROKE", code=30,
        message="stroke 51 mm > 50 mm", step=4, value=0.051,
    )  # fmt: skip
    stat = StatusRecord(
        mono_ns=5, node="rig", state="RUNNING", steps=4, rejected=2,
        by_reason={"TRUNCATED": 2}, compute_max_us=None,
    )  # fmt: skip
    for rec in (full, missed, ev, stat):
        _check(json.loads(record_to_json(rec)), json_schema(type(rec)))
    assert "f_ss" not in json.loads(record_to_json(missed))


def test_not_a_message_class() -> None:
    with pytest.raises(TypeError):
        json_schema(dict)
