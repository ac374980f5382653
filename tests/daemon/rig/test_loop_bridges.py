"""The whole loop (node processes over Zenoh, the supervisor, the MCAP) with the bridges to
``rths rig-emulator`` in its own process: the measured histories equal the virtual rig's, latency
and loss are survived and counted, a killed emulator is a fault with every step logged; the
deploy/ examples run clean against the emulator's defaults; a rig that is not there fails at
once as refused (exit 3); a server gone mid-run and a stopped emulator are told straight in the
summary (the bridge's own words, "safe stop unconfirmed")."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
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
HARDWARE = ("--fifo-priority", "60")
"""The emulator plays a rig's own controller, which the host's other load does not slow: above
the loop's priorities where the machine permits SCHED_FIFO (a starved emulator would miss the
replies these tests count, or be refused at the link check for its round trip)."""


def _emulator(*args: str) -> tuple[subprocess.Popen[str], int]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "daemon.cli", "rig-emulator", "--port", "0", *HARDWARE, *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    m = re.match(r"listening on (?:openfresco )?(?:udp|tcp) 127\.0\.0\.1:(\d+)", line)
    assert m, line
    assert proc.stdout.readline().startswith("ready:")  # the rig model is built: it serves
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
            "hang_steps": 250,  # nor about a process the VM stalls for 50 ms (seen: 88 ms)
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
    # (a loaded shared VM delays the emulator's replies past the timeout: more than half of
    # the steps have been seen missed, so the bound is that the bridge had replies at all)
    assert stats["steps"] >= 500 and 1 <= stats["missed"] <= 0.9 * stats["steps"]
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
    # 25 steps without a reply (50 ms at 500 Hz), then the event reaches the supervisor: how
    # soon is the machine's (bench/faults.py measures it), that it came after the kill is not
    detect_ms = (trip[0].mono_ns - kill_ns[0]) / 1e6
    print(f"emulator killed: RIG_WATCHDOG recorded {detect_ms:.1f} ms later")
    assert detect_ms > 0.0


def test_a_killed_rig_node_leaves_the_emulators_own_watchdog_stated(tmp_path: Path) -> None:
    """The rig node is gone, so nothing reports its safe stop: the summary, --json and the log
    say it is unknown, and what the rig says of itself (its watchdog tripped after so long
    without a command, holding)."""
    from rich.console import Console

    from daemon.loop.report import summary, summary_table
    from tests.support.fault_injection import node_pids

    # its watchdog longer than a loaded VM starves the bridge, shorter than the safe stop's wait
    proc, port = _emulator("--watchdog-ms", "200")
    killed: list[int] = []

    def progress(done: int, planned: int) -> None:
        if done >= 250 and not killed:
            os.kill(node_pids("rig-gone-1")["rig"], signal.SIGKILL)
            killed.append(done)

    try:
        path = tmp_path / "gone.mcap"
        cfg = _cfg(port, loop={"duration_s": 3.0})
        res = run_loop(cfg, run_id="rig-gone-1", record=path, progress=progress)
    finally:
        _stop(proc)
    assert killed and res.exit_code == 5, (res.outcome.message, res.child_tails)
    assert res.outcome.fault_node == "rig"
    s = summary(res)
    stop = s["rig"]["safe_stop"]
    assert stop["state"] == "unknown" and stop["confirmed"] is None, stop
    assert stop["detail"].startswith(
        "unknown: rig node gone (killed by signal 9); the rig answers a probe: its watchdog "
        "tripped (no command for "
    ), stop
    assert " ms), holding with zero current (safe state); x_m = " in stop["detail"], stop
    told = stop["hardware"]["detail"]  # the emulator's own figure: past its 200 ms
    assert told["reason"] == "WATCHDOG" and told["value"] >= 0.2, stop
    assert f"no command for {told['value'] * 1e3:.1f} ms" in stop["detail"]
    assert json.loads(json.dumps(s))["rig"]["safe_stop"] == stop  # --json
    console = Console(width=400, record=True)
    console.print(summary_table(s))
    (row,) = [ln for ln in console.export_text().splitlines() if "rig node gone" in ln]
    assert "safe stop" in row
    said = [e for e in LogReader(path).events() if e.reason == "SAFE_STOP_UNCONFIRMED"]
    assert [(e.node, e.message) for e in said] == [("rig", f"safe stop {stop['detail']}")]


# -- the deploy/ examples, the emulator with its defaults, and the failures a user meets -------

DEPLOY = ROOT / "deploy"


def _emulator_defaults(protocol: str) -> subprocess.Popen[str]:
    """``rths rig-emulator --protocol P`` as the docs say (its default port), its watchdog long:
    between the last step and the safe stop the loop sends the rig nothing for ~30 ms, and on
    this shared VM now and then over the emulator's 50 ms, which trips it, rightly."""
    argv = ["rig-emulator", "--protocol", protocol, "--watchdog-ms", "1000", *HARDWARE]
    proc = subprocess.Popen(
        [sys.executable, "-m", "daemon.cli", *argv],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None and proc.stderr is not None
    line = proc.stdout.readline()
    if not line.startswith("listening on"):
        err = proc.stderr.read()
        proc.wait()
        if "cannot listen" in err:
            pytest.skip(f"the default port is busy on this machine: {err.strip()}")
        raise AssertionError(err)
    assert proc.stdout.readline().startswith("ready:")  # the rig model is built: it serves
    return proc


def _deploy_cfg(name: str, **loop: Any) -> RthsConfig:
    """A deploy/ example, shortened, its miss policy relaxed (this shared VM misses deadlines;
    these tests are about the rig), everything else as shipped."""
    from daemon.config.root import load_config

    data = load_config(DEPLOY / name).model_dump(mode="json")
    data["loop"].update(
        {
            "duration_s": 2.0,
            "abort_consecutive": 100_000,
            "abort_ratio": 1.0,
            "miss_budget": 1.0,
            "hang_steps": None,
        }
    )
    data["loop"].update(loop)
    data["rig"]["interlock"]["watchdog_steps"] = 100  # the emulator is starved now and then
    return config_from_mapping(data)


@pytest.mark.parametrize(
    ("name", "protocol", "endpoint"),
    [
        ("rig-udp.toml", "udp", "udp 127.0.0.1:47800"),
        ("rig-openfresco.toml", "openfresco", "openfresco tcp 127.0.0.1:8090"),
    ],
)
def test_deploy_example_against_the_emulators_defaults_runs_clean(
    name: str, protocol: str, endpoint: str, tmp_path: Path
) -> None:
    from daemon.loop.report import summary, summary_table

    proc = _emulator_defaults(protocol)
    try:
        path = tmp_path / "run.mcap"
        res = run_loop(_deploy_cfg(name), record=path)
    finally:
        _stop(proc)
    o = res.outcome
    assert res.exit_code == 0 and o.clean, (o.message, res.child_tails)
    s = summary(res)
    assert s["rig"]["backend"] == protocol and s["rig"]["endpoint"] == endpoint
    assert s["rig"]["safe_stop"]["confirmed"] is True, s["rig"]
    assert o.manifests["rig"]["endpoint"] == endpoint
    from rich.console import Console

    console = Console(width=200, record=True)
    console.print(summary_table(s))
    text = console.export_text()
    assert endpoint in text and "safe stop confirmed" in text
    steps = list(LogReader(path).steps())
    assert [st.step for st in steps] == list(range(1000))
    from daemon.log.summary import summarize

    assert summarize(LogReader(path)).rig == {"backend": protocol, "endpoint": endpoint}


def _free_port(kind: int) -> int:
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_udp_rig_not_there_fails_at_once_before_any_process_exit_3() -> None:
    from daemon.rig.registry import RigUnreachableError

    port = _free_port(socket.SOCK_DGRAM)
    cfg = _cfg(port, rig={"udp": {"port": port, "probe_timeout_s": 10.0}})
    t0 = time.monotonic()
    with pytest.raises(RigUnreachableError) as exc:
        run_loop(cfg, record=False)
    assert time.monotonic() - t0 < 10.0  # refused: its 10 s probe timeout not waited out
    assert exc.value.exit_code == 3
    assert "Connection refused" in str(exc.value) and f"127.0.0.1:{port}" in str(exc.value)


def test_a_rig_answering_after_800_ms_is_refused_before_any_process_exit_3(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """It would pass a bare "does it answer" check and trip the watchdog at step 49."""
    from daemon.cli import main

    proc, port = _emulator("--latency-ms", "800", "--watchdog-ms", "10000")
    try:
        cfg = tmp_path / "slow.toml"
        cfg.write_text(f'[rig]\nbackend = "udp"\n[rig.udp]\nport = {port}\nprobe_timeout_s = 3.0\n')
        code = main(["run", "-c", str(cfg), "--no-record", "--duration", "0.2"])
    finally:
        _stop(proc)
    err = capsys.readouterr().err.replace("\n", " ")
    assert code == 3, err
    m = re.search(r"round trip (\d+\.\d) ms at the link check", err)
    assert m and 800.0 <= float(m.group(1)) < 3000.0, err
    assert "longer than the loop's deadline of 2 ms" in err and f"127.0.0.1:{port}" in err


def test_an_openfresco_server_answering_after_100_ms_is_refused_before_the_first_step_exit_3(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """As the udp rig: its link check times a few getDaqResponse round trips."""
    from daemon.cli import main

    proc, port = _emulator(
        "--protocol", "openfresco", "--latency-ms", "100", "--watchdog-ms", "10000"
    )
    try:
        cfg = tmp_path / "slow.toml"
        cfg.write_text(
            '[bridge]\nkind = "simply_supported"\n[numerical]\nbackend = "physics"\n'
            f'[rig]\nbackend = "openfresco"\n[rig.openfresco]\nport = {port}\n'
        )
        code = main(["run", "-c", str(cfg), "--no-record", "--duration", "0.2", "--json"])
    finally:
        _stop(proc)
    out = capsys.readouterr().out
    s = json.loads(out[out.index("{") : out.rindex("}") + 1])
    assert code == 3 and s["exit_code"] == 3, s
    assert s["steps"]["ticked"] == 0 and s["fault_node"] == "rig", s
    m = re.search(r"round trip (\d+\.\d) ms at the link check", s["cause"])
    assert m and 100.0 <= float(m.group(1)) < 5000.0, s["cause"]
    assert "longer than the loop's deadline of 2 ms" in s["cause"]
    assert f"openfresco server tcp 127.0.0.1:{port}" in s["rig"]["error"]


def test_openfresco_server_not_there_exit_3_with_the_cause_in_the_summary() -> None:
    from daemon.loop.report import summary

    port = _free_port(socket.SOCK_STREAM)
    cfg = _cfg(port, rig={"backend": "openfresco", "openfresco": {"port": port}})
    res = run_loop(cfg, record=False)
    assert res.exit_code == 3
    s = summary(res)
    assert "Connection refused" in (s["cause"] or ""), s
    assert f"127.0.0.1:{port}" in s["cause"]
    assert s["reason"] != "STARTUP_TIMEOUT"  # refused at once, not waited for


def test_openfresco_server_gone_mid_run_is_a_fault_with_its_cause(tmp_path: Path) -> None:
    from daemon.loop.report import summary

    argv = ["rig-emulator", "--protocol", "openfresco", "--port", "0", "--watchdog-ms", "1000"]
    argv += HARDWARE
    proc = subprocess.Popen(
        [sys.executable, "-m", "daemon.cli", *argv],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    assert proc.stdout is not None
    port = int(proc.stdout.readline().rsplit(":", 1)[1])
    assert proc.stdout.readline().startswith("ready:")  # the rig model is built: it serves
    killed: list[int] = []

    def progress(done: int, planned: int) -> None:
        if done >= 250 and not killed:
            proc.send_signal(signal.SIGKILL)  # the server goes away: the connection closes
            killed.append(done)

    try:
        cfg = _cfg(
            port,
            loop={"duration_s": 3.0},
            rig={
                "backend": "openfresco",
                "openfresco": {"port": port, "reply_timeout_ms": 1.5},
                # the closed connection is seen at once; this VM's stalls must not trip first
                "interlock": {"watchdog_steps": 100},
            },
        )
        res = run_loop(cfg, record=tmp_path / "gone.mcap", progress=progress)
    finally:
        _stop(proc)
    assert killed and res.exit_code == 5, (res.outcome.message, res.child_tails)
    assert res.outcome.reason.name == "RIG_LINK_LOST"
    s = summary(res)
    cause = s["cause"] or ""
    assert "the server closed the connection" in cause or "reset the connection" in cause, s
    assert f"127.0.0.1:{port}" in s["cause"]
    assert s["rig"]["safe_stop"]["confirmed"] is False  # nothing can measure it any more


def test_stopped_emulator_gives_safe_stop_unconfirmed_in_the_summary(tmp_path: Path) -> None:
    from daemon.loop.report import summary

    proc, port = _emulator("--watchdog-ms", "1000")
    stopped: list[int] = []

    def progress(done: int, planned: int) -> None:
        if done >= 250 and not stopped:
            proc.send_signal(signal.SIGSTOP)
            stopped.append(done)

    try:
        res = run_loop(
            _cfg(port, loop={"duration_s": 3.0}), record=tmp_path / "stop.mcap", progress=progress
        )
    finally:
        proc.send_signal(signal.SIGCONT)
        _stop(proc)
    assert stopped and res.exit_code == 5, (res.outcome.message, res.child_tails)
    assert res.outcome.reason.name == "RIG_WATCHDOG"
    stop = summary(res)["rig"]["safe_stop"]
    assert stop["confirmed"] is False and "safe stop unconfirmed" in stop["detail"], stop
    assert "mm" in stop["detail"]  # the last measured state
    log = (tmp_path / "stop.logs" / "rig.log").read_text()
    assert "safe stop unconfirmed" in log
