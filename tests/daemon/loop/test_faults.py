"""Fault injection with real processes: each case starts a run, injects one fault, and asserts
what the bench must do (tests/support/fault_injection.py has the expectations; bench/faults.py
runs the whole matrix and prints the detection times).

The default suite runs a representative part of the matrix, one run each: every process
flooded at once with malformed payloads, the rig killed, the numerical node hung, the supervisor
killed, the supervisor hung; and (slow) each process stopped five times, named every time.
Hang detection is set to 150 steps (300 ms) here, because this shared VM pauses single
processes for ~50 ms every few seconds and a tighter limit would call those hangs; the outcomes
do not depend on it. How soon a fault is detected is the machine's, not asserted here:
bench/faults.py measures the detection times with hang_steps = 20 against the 50 ms target.
"""

from __future__ import annotations

import json
import random
import re
from pathlib import Path

import pytest

from daemon.log.reader import LogReader
from messages.definitions import ControllerOutput, Event, NumericalOutput, RigOutput, Status
from messages.wire import Decoder, Rejection, RejectReason
from tests.support.fault_injection import (
    MALFORMED_KINDS,
    NODES,
    CaseResult,
    FaultCase,
    malformed_payload,
    run_case,
)

EXPECTED_REASON = {
    "wrong_size": RejectReason.WRONG_SIZE,
    "truncated": RejectReason.TRUNCATED,
    "wrong_version": RejectReason.WRONG_VERSION,
    "wrong_type": RejectReason.UNEXPECTED_TYPE,
    "wrong_run": RejectReason.WRONG_RUN,
    "nan": RejectReason.NON_FINITE,
    "pos_inf": RejectReason.NON_FINITE,
    "neg_inf": RejectReason.NON_FINITE,
    "past_step": RejectReason.PAST_STEP,
    "future_step": RejectReason.FUTURE_STEP,
}


@pytest.mark.parametrize("cls", [NumericalOutput, ControllerOutput, RigOutput, Event, Status])
@pytest.mark.parametrize("kind", MALFORMED_KINDS)
def test_every_flood_payload_is_rejected_for_its_reason(cls: type, kind: str) -> None:
    """A node decodes its input for exactly the step it expects: each payload fails one check."""
    rng = random.Random(kind)
    expected = 1234
    dec = Decoder("bench-a-1", (cls,))
    for _ in range(20):
        data = malformed_payload(kind, cls, "bench-a-1", expected, rng)
        res = dec.decode(data, expected, expected)
        assert isinstance(res, Rejection), (kind, res)
        if kind in EXPECTED_REASON:
            assert res.reason is EXPECTED_REASON[kind], (kind, res)
    assert dec.stats.rejected() == 20 and dec.stats.accepted == 0


HANG = 150


def _check(res: CaseResult) -> None:
    assert res.passed, json.dumps(res.as_dict(), indent=2, default=str)


# the runs of fault_config: rt.profile off, a policy no miss ends (the cases are about
# faults), so the file runs beside the real-time group (tests/conftest.py)
pytestmark = [pytest.mark.zenoh, pytest.mark.off_clock]


def test_flooding_every_process_leaves_the_run_untouched(tmp_path: Path) -> None:
    res = run_case(FaultCase("numerical", "flood"), tmp_path, flood_nodes=NODES, flood_s=1.0,
                   flood_rate_hz=600.0, hang_steps=HANG)  # fmt: skip
    _check(res)
    assert res.exit_code == 0 and res.reason == "COMPLETED"
    # at whatever rate the machine let the flooder send: every payload refused
    for node in ("numerical", "controller", "rig", "supervisor"):
        got = res.rejected[node]  # the clock's past-step forces are counted late, not rejected
        assert got["rejected"] + got.get("late", 0) >= got["sent"] > 0, (node, got)


def test_a_killed_rig_is_detected_and_the_actuator_stopped(tmp_path: Path) -> None:
    res = run_case(FaultCase("rig", "sigkill"), tmp_path, hang_steps=HANG)
    _check(res)
    assert res.exit_code == 5 and res.reason == "NODE_VANISHED" and res.fault_node == "rig"
    assert res.detection_ms is not None  # how soon is the machine's: the supervisor's event
    assert res.steps_recorded == res.steps_ticked and res.log_complete
    # the virtual rig died with its node: its safe stop is stated as unknown, and why
    detail = "unknown: rig node gone (killed by signal 9); the virtual rig ran inside the node"
    assert res.rig_stop == {"state": "unknown", "confirmed": None, "detail": detail}
    log = tmp_path / f"rig-sigkill-{res.attempts}" / "run.mcap"
    said = [e for e in LogReader(log).events() if e.reason == "SAFE_STOP_UNCONFIRMED"]
    assert [(e.node, e.severity, e.message) for e in said] == [
        ("rig", "FAULT", f"safe stop {detail}")
    ]


def test_a_hung_numerical_node_is_named_within_hang_steps(tmp_path: Path) -> None:
    res = run_case(FaultCase("numerical", "sigstop"), tmp_path, hang_steps=HANG)
    _check(res)
    assert res.exit_code == 5 and res.reason == "NODE_HUNG" and res.fault_node == "numerical"
    assert "hung" in res.message
    # after the signal, and not before the clock had been silent for the hang limit by the
    # supervisor's own reckoning (how many steps that was after the signal is the machine's: a
    # starved clock's last output may come well before it)
    assert res.detection_steps is not None and res.detection_steps > 0
    silent = re.search(r"no output for (\d+) ms", res.message)
    assert silent and int(silent.group(1)) >= HANG * 2, res.message


def test_a_killed_supervisor_leaves_a_recoverable_log_and_a_stopped_rig(tmp_path: Path) -> None:
    res = run_case(FaultCase("supervisor", "sigkill"), tmp_path, hang_steps=HANG)
    _check(res)
    assert res.exit_code == -9 and res.log_complete is False
    assert res.steps_recovered == res.steps_recorded and res.steps_recovered
    assert res.detection_ms is not None


def test_a_hung_supervisor_makes_the_nodes_stop_the_rig(tmp_path: Path) -> None:
    res = run_case(FaultCase("supervisor", "sigstop"), tmp_path, hang_steps=HANG)
    _check(res)
    assert res.detected_by in ("controller", "rig")
    # after the signal, and once the clock's own reckoning of the beat's silence reached the
    # hang limit (from the last beat it got, which a loaded host may have held back long
    # before the signal: the steps from the signal are the machine's)
    assert res.detection_steps is not None and res.detection_steps > 0
    log = tmp_path / f"supervisor-sigstop-{res.attempts}" / "run.mcap"
    said = [e for e in LogReader(log).events() if e.reason == "SUPERVISOR_STALLED"]
    assert said and said[0].node == "numerical" and said[0].value >= HANG * 2, said
    # let go, the supervisor names its own stall, not the clock it found silent
    assert res.exit_code == 5 and res.reason == "SUPERVISOR_STALLED"
    assert res.fault_node == "supervisor" and "supervisor stalled" in res.message


NAMED_RUNS = 5
"""SIGSTOPs of each process in :func:`test_each_stopped_process_is_named_every_time`."""
NAMED_SHUTDOWN_S = 1.0
"""``loop.shutdown_timeout_s`` of those runs: a stopped node never exits, so each of its runs
waits this long twice (for the nodes to leave, then for the terminated ones) before the kill;
the survivors have left well within it, and the naming is decided before it."""


@pytest.mark.slow
def test_each_stopped_process_is_named_every_time(tmp_path: Path) -> None:
    """Each process stopped (SIGSTOP) 5 times, each in a run of 1.5 s: the summary names the
    stopped process every time, 20 of 20 (the supervisor its own stall, the nodes' stop on its
    missing beat the consequence; a node after the clock, not the clock its watchdog stopped).
    A run that faulted on its own before the signal (a VM pause) is run again."""
    got: dict[str, list[str | None]] = {node: [] for node in NODES}
    failed = []
    for i in range(NAMED_RUNS):
        for node in NODES:
            res = run_case(FaultCase(node, "sigstop"), tmp_path / f"{i}", duration_s=1.5,
                           inject_after_steps=200, hang_steps=HANG, retries=2,
                           loop={"shutdown_timeout_s": NAMED_SHUTDOWN_S})  # fmt: skip
            got[node].append(res.fault_node)
            if not res.passed:
                failed.append(res.as_dict())
    assert got == {node: [node] * NAMED_RUNS for node in NODES}, json.dumps(got)
    assert not failed, json.dumps(failed, indent=2, default=str)
