"""Key expressions: everything of a run under rths/<run_id>/, run ids that fit a key chunk."""

from __future__ import annotations

import re

import pytest

from messages.codes import MessageType
from messages.keys import (
    CONTROLLER,
    LOOP_NODES,
    NODES,
    NUMERICAL,
    RIG,
    SUPERVISOR,
    InvalidRunIdError,
    Keys,
    new_run_id,
    validate_run_id,
)


def test_keys_of_a_run() -> None:
    k = Keys("r1")
    assert k.command == "rths/r1/command"
    assert k.numerical_out == k.output(NUMERICAL) == "rths/r1/out/numerical"
    assert k.controller_out == k.output(CONTROLLER) == "rths/r1/out/controller"
    assert k.rig_out == k.output(RIG) == "rths/r1/out/rig"
    assert k.alive(RIG) == "rths/r1/alive/rig"
    assert k.alive_all == "rths/r1/alive/*"
    assert k.event(SUPERVISOR) == "rths/r1/event/supervisor"
    assert k.status(NUMERICAL) == "rths/r1/status/numerical"
    assert k.everything == "rths/r1/**"
    assert LOOP_NODES == ("numerical", "controller", "rig") and SUPERVISOR in NODES


def test_two_runs_share_no_key() -> None:
    a, b = Keys("bench-a"), Keys("bench-b")
    ka = {a.command, a.numerical_out, a.controller_out, a.rig_out}
    ka |= {a.alive(n) for n in NODES} | {a.event(n) for n in NODES}
    kb = {b.command, b.numerical_out, b.controller_out, b.rig_out}
    kb |= {b.alive(n) for n in NODES} | {b.event(n) for n in NODES}
    assert not ka & kb
    assert all(x.startswith("rths/bench-a/") for x in ka)
    # a prefix-sharing run id does not match the other's wildcard
    assert not Keys("bench").everything.startswith("rths/bench-a")


def test_replay_namespace() -> None:
    k = Keys.replay("r1")
    assert k.rig_out == "rths_replay/r1/out/rig" and k.root == "rths_replay"
    with pytest.raises(ValueError):
        Keys("r1", root="other")


def test_replayed_log_channels() -> None:
    k = Keys.replay("r1")
    assert k.log("/rths/step") == "rths_replay/r1/log/step"
    assert (
        k.log("/rths/event") == "rths_replay/r1/log/event" and k.log_all == "rths_replay/r1/log/*"
    )
    for bad in ("/rths/", "/a/b*", "/rths/x y"):
        with pytest.raises(ValueError, match="cannot be one chunk"):
            k.log(bad)


def test_message_type_and_node_of_keys() -> None:
    k = Keys("r1")
    assert k.message_type(k.numerical_out) is MessageType.NUMERICAL_OUTPUT
    assert k.message_type(k.rig_out) is MessageType.RIG_OUTPUT
    assert k.message_type(k.event(RIG)) is MessageType.EVENT
    assert k.message_type(k.status(RIG)) is MessageType.STATUS
    assert k.message_type(k.alive(RIG)) is None
    assert k.message_type("rths/r2/out/rig") is None
    assert k.node_of(k.alive(CONTROLLER)) == CONTROLLER
    assert k.node_of("rths/r2/alive/rig") is None
    assert k.node_of("rths/r1/alive/ghost") is None


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "$x", "-lead", "a b", "x" * 65, "é", "a?b"])
def test_invalid_run_ids(bad: str) -> None:
    with pytest.raises(InvalidRunIdError, match="invalid run id"):
        validate_run_id(bad)
    with pytest.raises(InvalidRunIdError):
        Keys(bad)


def test_unknown_node_names() -> None:
    with pytest.raises(ValueError, match="unknown node"):
        Keys("r1").alive("ghost")
    with pytest.raises(ValueError, match="no output key"):
        Keys("r1").output(SUPERVISOR)


def test_new_run_id_is_valid_and_fresh() -> None:
    a = new_run_id(0.0)
    assert re.fullmatch(r"19700101T000000-[0-9a-f]{4}", a)
    assert validate_run_id(new_run_id()) and len({new_run_id() for _ in range(50)}) > 40
