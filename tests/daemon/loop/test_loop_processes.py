"""The real loop: node processes talking over Zenoh on loopback, the supervisor, the MCAP log.

Each test starts real OS processes (``python -m daemon.cli node NAME``) and keeps the run to a
second or two of simulated time on the simply supported bridge (no eigen-analysis at start-up).
Deadline misses happen on a shared VM; the checks hold whatever their number, because the
supervisor records the force it handed each step and a replay of those forces through the same
numerics must reproduce the recorded run exactly.
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from daemon.config.root import RthsConfig, config_from_mapping
from daemon.log.reader import LogReader
from daemon.loop.chain import recorded_decisions, run_chain
from daemon.loop.launcher import run_loop
from daemon.loop.report import summary
from daemon.loop.steps import LstmBackend, PhysicsBackend
from daemon.transport.session import resolve_listen
from messages.records import ATTACH_CONFIG, ATTACH_MANIFEST, META_RESULT, META_RT
from tests.support.runkey import write_key_file

pytestmark = pytest.mark.zenoh

ROOT = Path(__file__).resolve().parents[3]
NODE_CMD = (sys.executable, "-m", "daemon.cli", "node")
RUN_CMD = (sys.executable, "-m", "daemon.cli", "run", "--json")


def _cfg(**sections: Any) -> RthsConfig:
    base: dict[str, Any] = {
        "bridge": {"kind": "simply_supported"},
        "numerical": {"backend": "physics"},  # the LSTM is for the suspension bridge
        "loop": {
            "duration_s": 1.0,
            "abort_consecutive": 100_000,  # a shared VM stalls; these tests are not about that
            "abort_ratio": 1.0,
            "miss_budget": 1.0,
            "hang_steps": 250,  # nor about a process it stalls past 44 ms (a hang's limit)
            "safe_stop_ramp_s": 0.1,
            "startup_timeout_s": 60.0,
        },
    }
    for name, values in sections.items():
        base[name] = {**base.get(name, {}), **values}
    return config_from_mapping(base)


def _replay_check(cfg: RthsConfig, path: Path, backend: Any) -> list[Any]:
    """Replay the recorded forces through the chain; the recorded signals must match exactly."""
    steps = list(LogReader(path).steps())
    n = len(steps)
    assert [s.step for s in steps] == list(range(n))
    applied, observed = recorded_decisions(steps)
    chain = run_chain(cfg, n, f_applied=applied, observed=observed, numerical=backend)
    # a message that reached the supervisor only after its step was closed is not in the
    # record; how many depends on the machine's load, so only a floor is asserted
    have = [s for s in steps if s.u_ss is not None]
    assert len(have) >= 0.25 * n
    idx = [s.step for s in have]
    rec = np.array([[s.u_ss, s.a_body, s.v_body, s.v_bogie] for s in have])
    np.testing.assert_array_equal(rec, chain.outputs[idx])
    with_rig = [s for s in steps if s.f_ss is not None and s.x_m is not None]
    assert len(with_rig) >= 0.25 * n
    j = [s.step for s in with_rig]
    np.testing.assert_array_equal([s.f_ss for s in with_rig], chain.f_ss[j])
    np.testing.assert_array_equal([s.x_m for s in with_rig], chain.x_m[j])
    # a step that missed its deadline passes the last good force on; one on time its own
    for a, b in itertools.pairwise(steps):
        if not b.deadline_miss and b.f_ss is not None:
            assert b.f_ss_applied == b.f_ss
        if b.deadline_miss:
            assert b.f_ss_applied == a.f_ss_applied
    return steps


def test_a_clean_run_is_recorded_and_replays_exactly(tmp_path: Path) -> None:
    cfg = _cfg()
    path = tmp_path / "run.mcap"
    res = run_loop(cfg, record=path)
    o = res.outcome
    assert res.exit_code == 0 and o.clean, (o.message, res.child_tails)
    assert o.steps_ticked == o.steps_planned == 500
    assert set(res.children.values()) == {0}
    assert o.safe_stop_s is not None and o.safe_stop_s < 3.0
    lat = o.latency_us[np.isfinite(o.latency_us)]
    steps = _replay_check(cfg, path, PhysicsBackend(cfg))
    # the deadline's latency: F_ss at the numerical node, else the supervisor's arrival
    step_lat = [
        s.force_latency_us if s.force_latency_us is not None else s.lat_step_us for s in steps
    ]
    assert lat.size == sum(v is not None for v in step_lat) > 0
    assert np.all(lat > 0)
    assert sum(s.deadline_miss for s in steps) == o.misses  # skipped slots counted apart
    r = LogReader(path)
    assert json.loads(r.attachment(ATTACH_CONFIG)) == cfg.model_dump(mode="json")
    manifest = json.loads(r.attachment(ATTACH_MANIFEST))
    assert manifest["backend"] == "physics" and manifest["n_steps"] > 500
    list(r.steps())  # a full pass reads the summary's metadata
    assert r.metadata[META_RESULT]["reason"] == "COMPLETED"
    assert any(k.startswith("numerical.") for k in r.metadata[META_RT])
    # the machine's CPU while the clock ran: the run kept it busy, and says how much was stolen
    assert o.cpu is not None and 0.0 < o.cpu.busy_pct <= 100.0 and o.cpu.steal_pct >= 0.0
    assert json.loads(r.metadata[META_RESULT]["cpu"]) == o.cpu.as_dict()
    assert summary(res)["cpu"] == o.cpu.as_dict()


def test_startup_is_refused_until_every_node_is_up(tmp_path: Path) -> None:
    (listen,) = resolve_listen(["tcp/127.0.0.1:0"])
    # a node started elsewhere shares the run's key from a file
    key = write_key_file(tmp_path / "run.key")
    cfg = _cfg(
        loop={"spawn": ["numerical", "controller"], "startup_timeout_s": 4.0, "key_file": str(key)},
        zenoh={"listen": [listen]},
    )
    res = run_loop(cfg, record=False)
    assert res.exit_code == 3
    msg = res.outcome.message
    assert "not every node came up within 4 s: missing" in msg and msg.endswith("rig")
    assert res.outcome.steps_ticked == 0
    # the same run with the rig started by hand, as on another machine (rths node)
    cfg_file = tmp_path / "c.json"
    data = cfg.model_dump(mode="json")
    data["loop"]["startup_timeout_s"] = 60.0
    cfg_file.write_text(json.dumps(data))
    rig = subprocess.Popen(
        [*NODE_CMD, "rig", "-c", str(cfg_file), "--run-id", "handmade-1", "--connect", listen],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        res = run_loop(config_from_mapping(data), run_id="handmade-1", record=False)
        assert res.exit_code == 0, res.outcome.message
        assert rig.wait(10.0) == 0
    finally:
        if rig.poll() is None:
            rig.kill()
            rig.wait()


def test_deadline_policy_aborts_and_holds_the_force(tmp_path: Path) -> None:
    # a node that falls 25 steps behind on a loaded machine is not what this test is about
    cfg = _cfg(
        loop={"deadline_s": 50e-6, "abort_consecutive": 25, "hang_steps": 250, "duration_s": 2.0}
    )
    path = tmp_path / "abort.mcap"
    res = run_loop(cfg, record=path)
    o = res.outcome
    assert res.exit_code == 4 and o.reason.name == "DEADLINE_CONSECUTIVE", o.message
    # the 25th miss is step 24's (its verdict comes with NumericalOutput(25)); the supervisor
    # closes steps in batches, so the abort counts 25 or a few more steps, and SAFE_STOP reaches
    # the clock within a few periods (20 ms allowed for a loaded machine). A slot the clock
    # skipped (a stall of a loaded machine) counts as a miss too, one step fewer recorded
    assert 25 <= o.steps_ticked + o.skipped_slots <= 25 + 10
    steps = list(LogReader(path).steps())
    assert all(s.deadline_miss and s.held for s in steps)
    assert all(s.f_ss_applied == 0.0 for s in steps)  # nothing on time: F_ss(−1) = 0 held
    assert o.safe_stop_s is not None  # the rig was still brought to its safe state


def _tiny_model(path: Path) -> None:
    from daemon.store.model import save_model
    from substructures.lstm.architecture import LstmArchitecture
    from substructures.lstm.normalisation import Normalisation

    arch = LstmArchitecture(hidden_size=8, num_layers=1)
    rng = np.random.default_rng(3)
    arrays = {
        k: (0.3 * rng.standard_normal(s)).astype(np.float32)
        for k, s in arch.tensor_shapes().items()
    }
    norm = Normalisation(
        np.array([0.0, 0.0]), np.array([2e3, 1e-3]), np.zeros(4), np.array([2e-3, 0.1, 0.01, 0.03])
    )
    save_model(path, arch, arrays, norm, dt=0.002, dataset={"content_hash": "sha256:test"})


def test_the_lstm_backend_runs_in_the_loop(tmp_path: Path) -> None:
    """The backend is a config choice: a (random, tiny) LSTM model folder drives the loop."""
    model = tmp_path / "model"
    _tiny_model(model)
    cfg = _cfg(numerical={"backend": "lstm", "model": str(model)})
    path = tmp_path / "lstm.mcap"
    res = run_loop(cfg, record=path)
    assert res.exit_code == 0, (res.outcome.message, res.child_tails)
    _replay_check(cfg, path, LstmBackend(cfg))
    manifest = json.loads(LogReader(path).attachment(ATTACH_MANIFEST))
    assert manifest["format"] == "rths-lstm-model"  # the model folder's own model.json


def _run_cli(tmp_path: Path, run_id: str, duration: float) -> subprocess.Popen[bytes]:
    cfg_file = tmp_path / "c.json"
    cfg_file.write_text(json.dumps(_cfg(loop={"duration_s": duration}).model_dump(mode="json")))
    return subprocess.Popen(
        [*RUN_CMD, "-c", str(cfg_file), "--run-id", run_id, "--record", str(tmp_path / "cli.mcap")],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


def _wait_running(tmp_path: Path, proc: subprocess.Popen[bytes], timeout: float = 60.0) -> None:
    log = tmp_path / "cli.logs" / "supervisor.log"
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        text = log.read_text() if log.exists() else ""
        if all(f"node {n} is up" in text for n in ("numerical", "controller", "rig")):
            time.sleep(0.5)  # into the run
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise AssertionError("the nodes did not come up")


def _node_pids(run_id: str) -> dict[str, int]:
    out = {}
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"node" in cmd and run_id.encode() in cmd:
            out[cmd[cmd.index(b"node") + 1].decode()] = int(pid)
    return out


def test_ctrl_c_stops_safely_and_finishes_the_log(tmp_path: Path) -> None:
    proc = _run_cli(tmp_path, "sigint-1", 4.0)
    _wait_running(tmp_path, proc)
    assert set(_node_pids("sigint-1")) == {"numerical", "controller", "rig"}
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err.decode()
    s = json.loads(out)
    assert s["reason"] == "USER_INTERRUPT" and 0 < s["steps"]["ticked"] < s["steps"]["planned"]
    assert s["timing_s"]["safe_stop"] is not None
    assert set(s["node_exit_codes"].values()) == {0}
    assert _node_pids("sigint-1") == {}
    r = LogReader(tmp_path / "cli.mcap")
    assert len(list(r.steps())) == s["steps"]["ticked"]
    assert r.truncation is None and r.metadata[META_RESULT]["reason"] == "USER_INTERRUPT"


def test_a_killed_node_is_a_fault_and_the_rest_stop_safely(tmp_path: Path) -> None:
    proc = _run_cli(tmp_path, "kill-1", 4.0)
    _wait_running(tmp_path, proc)
    pids = _node_pids("kill-1")
    os.kill(pids["numerical"], signal.SIGKILL)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 5, err.decode()
    s = json.loads(out)
    assert s["reason"] == "NODE_VANISHED" and s["fault_node"] == "numerical"
    assert s["node_exit_codes"]["numerical"] == -signal.SIGKILL
    assert s["node_exit_codes"]["controller"] == 0 and s["node_exit_codes"]["rig"] == 0
    assert s["timing_s"]["safe_stop"] is not None
    steps = list(LogReader(tmp_path / "cli.mcap").steps())
    assert len(steps) == s["steps"]["ticked"] > 0


def test_a_second_ctrl_c_forces_the_exit(tmp_path: Path) -> None:
    proc = _run_cli(tmp_path, "sigint-2", 4.0)
    _wait_running(tmp_path, proc)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err.decode()
    assert json.loads(out)["reason"] == "USER_INTERRUPT"
    assert _node_pids("sigint-2") == {}  # terminated (or killed), then joined
    r = LogReader(tmp_path / "cli.mcap")
    assert sum(1 for _ in r.steps()) > 0 and r.truncation is None  # the log is still finished
