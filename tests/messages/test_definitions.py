"""The message classes: built by plain stores, yet frozen dataclasses in every respect."""

from __future__ import annotations

import copy
import dataclasses

import pytest

from messages.codes import NodeId, Reason, Severity
from messages.definitions import MESSAGE_CLASSES, Event, NumericalOutput, RigOutput


def _values(cls: type) -> tuple:
    return tuple(
        float(i) + 0.5 if f.metadata["wire"] == "d" else i
        for i, f in enumerate(dataclasses.fields(cls))
    )


@pytest.mark.parametrize("cls", list(MESSAGE_CLASSES.values()), ids=lambda c: c.__name__)
def test_a_message_is_the_frozen_dataclass_it_declares(cls: type) -> None:
    vals = _values(cls)
    msg = cls(*vals)
    assert type(msg) is cls
    assert dataclasses.astuple(msg) == vals
    assert msg == cls(*vals) and hash(msg) == hash(cls(*vals))
    assert msg != cls(*vals[:-1], vals[-1] + 1)
    assert copy.deepcopy(msg) == msg
    name = dataclasses.fields(cls)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(msg, name, vals[0])
    # slots: no other attribute (Python 3.11's frozen __setattr__ raises a TypeError for it)
    with pytest.raises((AttributeError, TypeError)):
        msg.not_a_field = 1
    assert dataclasses.replace(msg, **{name: vals[1]}) == cls(vals[1], *vals[1:])


def test_keywords_wrong_counts_and_repr() -> None:
    m = RigOutput(f_ss=1.0, current_cmd=2.0, current=3.0, stroke=4.0, stroke_velocity=5.0,
                  compute_us=6.0, flags=7)  # fmt: skip
    assert m == RigOutput(1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7)
    assert repr(m).startswith("RigOutput(f_ss=1.0, current_cmd=2.0")
    with pytest.raises(TypeError):
        RigOutput(1.0, 2.0)  # type: ignore[call-arg]
    with pytest.raises(TypeError):
        NumericalOutput(*range(13))  # type: ignore[arg-type]
    e = Event(NodeId.RIG, Severity.WARNING, Reason.RIG_WATCHDOG, 3.0, "late")
    assert e.message == "late" and e.node is NodeId.RIG
