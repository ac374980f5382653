"""The hardware bridges against the emulator on loopback (real sockets): the same plant gives the
virtual rig's histories, latency and loss are survived and counted, a killed emulator ends in a
safe stop within the watchdog time with every step in the MCAP."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from daemon.config.root import config_from_mapping
from daemon.log.recorder import Recorder
from daemon.loop.chain import run_chain
from daemon.loop.steps import PhysicsBackend
from daemon.rig.emulator import RigEmulator
from messages.codes import Reason, RigFlags

N = 1500  # 3 s of the route: the approach and the first metres of the side span


def _peak_diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(a)))


@pytest.mark.parametrize("emulator", ["udp", "openfresco"], indirect=True)
def test_same_plant_zero_latency_matches_virtual(
    emulator: RigEmulator, numerical: PhysicsBackend, bridge_config: Any
) -> None:
    proto = emulator.protocol
    cfg = bridge_config(proto, emulator.address[1])
    virtual = run_chain(
        config_from_mapping({"rig": {"law_timing": "causal"}}), N, numerical=numerical
    )
    res = run_chain(cfg, N, numerical=numerical)
    assert res.outcome == "completed", res.events
    assert res.stats["missed"] == 0 and res.stats["rejected"] == {}
    assert res.flags[0] & RigFlags.HARDWARE
    # the criterion is 1 % of peak; the same numerics over the socket give ~0
    assert _peak_diff(virtual.a_body, res.a_body) <= 0.01
    assert _peak_diff(virtual.a_body, res.a_body) <= 1e-12
    assert _peak_diff(virtual.f_ss, res.f_ss) <= 1e-12
    assert emulator.stats.sessions == 1


@pytest.mark.parametrize("emulator", ["udp", "openfresco"], indirect=True)
def test_latency_and_loss_complete_with_misses_counted(
    emulator: RigEmulator, numerical: PhysicsBackend, bridge_config: Any
) -> None:
    emulator.latency_s = 0.5e-3
    emulator.loss = 0.01
    cfg = bridge_config(emulator.protocol, emulator.address[1], reply_timeout_ms=20.0)
    res = run_chain(cfg, 1000, numerical=numerical)
    assert res.outcome == "completed", res.events
    lost = emulator.stats.lost_in + emulator.stats.lost_out
    missed = res.stats["missed"]
    assert lost >= 3  # ~1 % of 1000 (udp: each direction)
    late = res.stats["rejected"].get("LATE", 0)  # a reply held up past the timeout (VM stall)
    assert 1 <= missed <= lost + late and missed == int((~res.fresh).sum())
    assert late <= 0.01 * len(res.fresh)
    assert (res.flags[~res.fresh] & RigFlags.HELD).all()
    # the rtt includes the added latency
    assert np.median(res.rtt_ns[res.fresh]) >= 0.5e6


def _start_emulator_process(watchdog_ms: float) -> tuple[subprocess.Popen[str], int]:
    root = Path(__file__).resolve().parents[3]
    argv = [sys.executable, "-m", "daemon.cli", "rig-emulator", "--port", "0"]
    proc = subprocess.Popen(
        [*argv, "--watchdog-ms", str(watchdog_ms)],
        cwd=root,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env={**os.environ, "PYTHONPATH": str(root)},
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    m = re.match(r"listening on udp 127\.0\.0\.1:(\d+)", line)
    assert m, line
    return proc, int(m.group(1))


def test_emulator_killed_mid_run_safe_stop_and_every_step_in_the_mcap(
    numerical: PhysicsBackend, bridge_config: Any, tmp_path: Path
) -> None:
    proc, port = _start_emulator_process(watchdog_ms=1000.0)
    try:
        cfg = bridge_config("udp", port, reply_timeout_ms=1.0, loop={"safe_stop_ramp_s": 0.05})
        killed: list[int] = []

        def kill() -> None:
            time.sleep(0.6)
            killed.append(time.monotonic_ns())
            proc.send_signal(signal.SIGKILL)

        threading.Thread(target=kill, daemon=True).start()
        path = tmp_path / "killed.mcap"
        rec = Recorder(path, run_id="rig-kill-test")
        rec.start()
        try:
            res = run_chain(cfg, 2000, numerical=numerical, rate_hz=500.0, recorder=rec)
        finally:
            rec.finish({"outcome": "test"})
    finally:
        proc.kill()
        proc.wait()
    assert res.outcome == "tripped" and killed
    k = res.fault_step
    assert k is not None
    trip = [e for e in res.events if e.reason is Reason.RIG_WATCHDOG]
    assert len(trip) == 1 and trip[0].step == k
    n_wd = cfg.rig.interlock.watchdog_steps
    # the trip ends the first streak of n_wd missing replies (a late reply on this loaded VM
    # may miss a step now and then before the kill: counted, not fatal)
    assert res.fresh[k - n_wd] and not res.fresh[k - n_wd + 1 : k + 1].any()
    assert (~res.fresh[: k - n_wd + 1]).sum() <= 0.05 * k
    from daemon.log.reader import LogReader

    # detection time: from the kill to the end of the trip step (its tick + the reply timeout)
    tick = {s.step: s.tick_ns for s in LogReader(path).steps()}
    detect_ms = (tick[k] - killed[0]) / 1e6 + 1.0
    print(f"emulator killed: watchdog trip {detect_ms:.1f} ms later, at step {k}")
    assert detect_ms <= 50.0  # a crash detected within 50 ms (25 steps)
    assert res.stop_steps == round(0.05 / 0.002)  # the ramp went on without answers
    reader = LogReader(path)
    steps = [s.step for s in reader.steps()]
    assert steps == list(range(k + 1))
    events = list(LogReader(path).events())
    assert any(e.reason == "RIG_WATCHDOG" and e.step == k for e in events)
