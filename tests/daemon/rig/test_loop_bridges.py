"""The whole loop (node processes over Zenoh, the supervisor, the MCAP) with the udp bridge to
``rths rig-emulator`` in its own process: the measured histories equal the virtual rig's, latency
and loss are survived and counted, a killed emulator is a fault with every step logged."""

from __future__ import annotations

import json
import re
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
from daemon.loop.steps import PhysicsBackend
from messages.codes import RigFlags

pytestmark = pytest.mark.zenoh

ROOT = Path(__file__).resolve().parents[3]


def _emulator(*args: str) -> tuple[subprocess.Popen[str], int]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "daemon.cli", "rig-emulator", "--port", "0", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    m = re.match(r"listening on udp 127\.0\.0\.1:(\d+)", line)
    assert m, line
    return proc, int(m.group(1))


def _cfg(port: int, **sections: Any) -> RthsConfig:
    base: dict[str, Any] = {
        "bridge": {"kind": "simply_supported"},
        "numerical": {"backend": "physics"},  # the LSTM is for the suspension bridge
        "loop": {
            "duration_s": 1.0,
            "abort_consecutive": 100_000,  # a shared VM stalls; these tests are not about that
            "abort_ratio": 1.0,
            "miss_budget": 1.0,
            "safe_stop_ramp_s": 0.1,
            "startup_timeout_s": 60.0,
        },
        "rig": {
            "backend": "udp",
            "udp": {"port": port, "reply_timeout_ms": 1.5},
            # 25 steps = 50 ms (the detection bound): this shared VM starves a process
            # for a few ms now and then, which 5 steps would take for a dead rig
            "interlock": {"watchdog_steps": 25},
        },
    }
    for name, values in sections.items():
        base[name] = {**base.get(name, {}), **values}
    return config_from_mapping(base)


@pytest.fixture(scope="module")
def ss_numerical() -> PhysicsBackend:
    return PhysicsBackend(config_from_mapping({"bridge": {"kind": "simply_supported"}}))


def _stop(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_loop_through_udp_equals_the_virtual_rig(tmp_path: Path, ss_numerical: Any) -> None:
    proc, port = _emulator("--watchdog-ms", "1000")
    try:
        # time-scaled to 100 Hz (10 ms deadline): this test is about the values, not the clock
        cfg = _cfg(port, loop={"rate_hz": 100.0, "duration_s": 0.6})
        path = tmp_path / "udp.mcap"
        res = run_loop(cfg, record=path)
    finally:
        _stop(proc)
    o = res.outcome
    assert res.exit_code == 0 and o.clean, (o.message, res.child_tails)
    steps = list(LogReader(path).steps())
    n = len(steps)
    assert [s.step for s in steps] == list(range(n)) and n == 300
    # replay the supervisor's force decisions through the virtual rig under the same law
    applied, observed = recorded_decisions(steps)
    causal = cfg.model_copy(update={"rig": cfg.rig.model_copy(update={"backend": "virtual"})})
    ref = run_chain(causal, n, numerical=ss_numerical, f_applied=applied, observed=observed)
    ok = [s for s in steps if s.a_body is not None and s.rig_flags is not None]
    assert len(ok) >= 0.1 * n  # steps whose rig values reached the supervisor in time
    idx = np.array([s.step for s in ok])
    a = np.array([s.a_body for s in ok])
    assert np.max(np.abs(a - ref.a_body[idx])) <= 0.01 * np.max(np.abs(ref.a_body))
    fresh = [s for s in ok if not s.rig_flags & RigFlags.HELD]
    assert all(s.rig_flags & RigFlags.HARDWARE for s in ok)
    j = np.array([s.step for s in fresh])
    x = np.array([s.x_m for s in fresh])  # the rig's measured x_m(k), not the controller's
    # (not exact: on a loaded VM the controller sometimes commands k before RigOutput(k−1)
    # reached it, and its ATS skips that measurement; the replay never does)
    assert np.max(np.abs(x - ref.x_m[j])) <= 0.05 * np.max(np.abs(ref.x_m))


def test_loop_with_latency_and_loss_completes_counting_misses(tmp_path: Path) -> None:
    # (the emulator's watchdog long: a 50 ms stall of this shared VM would trip it, rightly)
    proc, port = _emulator(
        "--latency-ms", "0.5", "--loss", "0.01", "--seed", "7", "--watchdog-ms", "1000"
    )
    try:
        path = tmp_path / "lossy.mcap"
        res = run_loop(
            _cfg(port, rig={"udp": {"port": port, "reply_timeout_ms": 1.5}}), record=path
        )
    finally:
        _stop(proc)
    o = res.outcome
    assert res.exit_code == 0 and o.clean, (o.message, res.child_tails)
    steps = list(LogReader(path).steps())
    assert [s.step for s in steps] == list(range(500))
    # the bridge counted every step without a valid reply (lost either way, or later than
    # the 1.5 ms timeout on this shared VM); the rig node logs its counts at the end
    line = next(
        ln
        for ln in (path.with_suffix(".logs") / "rig.log").read_text().splitlines()
        if "backend udp:" in ln
    )
    stats = json.loads(line.split("backend udp: ", 1)[1])
    assert stats["steps"] >= 500 and 1 <= stats["missed"] <= 0.2 * stats["steps"]
    with_rig = [s for s in steps if s.rig_flags is not None]
    held = [s for s in with_rig if s.rig_flags & RigFlags.HELD]
    assert len(held) <= stats["missed"]


def test_loop_emulator_killed_is_a_fault_with_every_step_logged(tmp_path: Path) -> None:
    proc, port = _emulator("--watchdog-ms", "1000")
    killed: list[int] = []
    kill_ns: list[int] = []

    def progress(done: int, planned: int) -> None:
        if done >= 250 and not killed:  # half a second into the run
            proc.send_signal(signal.SIGKILL)
            killed.append(done)
            kill_ns.append(time.monotonic_ns())

    try:
        cfg = _cfg(port, loop={"duration_s": 4.0})
        path = tmp_path / "killed.mcap"
        res = run_loop(cfg, record=path, progress=progress)
    finally:
        _stop(proc)
    o = res.outcome
    assert killed and res.exit_code == 5, (o.message, res.child_tails)
    assert o.reason.name == "RIG_WATCHDOG", o.message
    steps = list(LogReader(path).steps())
    n = len(steps)
    assert killed[0] <= n < 2000 and [s.step for s in steps] == list(range(n))
    events = list(LogReader(path).events())
    trip = [e for e in events if e.reason == "RIG_WATCHDOG"]
    assert trip, [e.reason for e in events]
    # 25 steps without a reply (50 ms at 500 Hz), then the event reaches the supervisor
    detect_ms = (trip[0].mono_ns - kill_ns[0]) / 1e6
    print(f"emulator killed: RIG_WATCHDOG recorded {detect_ms:.1f} ms later")
    assert detect_ms <= 250.0
