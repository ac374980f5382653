"""``rths run --live``, ``rths replay --live``, ``rths live`` and ``rths echo`` through the real
CLI: a Foxglove WebSocket client receives the records the MCAP log holds, field for field, from
a live run and from a replay; ``rths echo`` prints them; bad input exits 2 before anything
starts."""

from __future__ import annotations

import itertools
import json
import os
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from daemon.cli import main
from daemon.log.reader import LogReader
from messages.records import EVENT_TOPIC, STEP_TOPIC, EventRecord
from tests.daemon.conftest import fake_step
from tests.support.foxglove_ws import FoxgloveClient

ROOT = Path(__file__).resolve().parents[3]
CLI = (sys.executable, "-m", "daemon.cli")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _err(capsys: pytest.CaptureFixture[str]) -> str:
    return " ".join(capsys.readouterr().err.split())


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")


def _run_config(
    tmp_path: Path, duration_s: float = 1.0, approach_m: float | None = None, **zenoh: Any
) -> Path:
    """A second (``duration_s``) of the crossing on the simply supported bridge with the physics
    backend (fast to start), a deadline policy that never aborts on a loaded machine;
    ``approach_m``: each approach's length (m), for a run longer than the route's 4.5 s."""
    bridge: dict[str, Any] = {"kind": "simply_supported"}
    if approach_m is not None:
        bridge["approach_length"] = approach_m
    cfg = {
        "bridge": bridge,
        "numerical": {"backend": "physics"},
        "loop": {
            "duration_s": duration_s, "abort_consecutive": 100_000, "abort_ratio": 1.0,
            "miss_budget": 1.0,
            "safe_stop_ramp_s": 0.1, "startup_timeout_s": 60.0, "hang_steps": 250,
        },
        "zenoh": zenoh,
    }  # fmt: skip
    path = tmp_path / "run.json"
    path.write_text(json.dumps(cfg), encoding="utf-8")
    return path


def _logged(path: Path, topic: str = STEP_TOPIC) -> list[dict[str, Any]]:
    return [json.loads(m.data) for m in LogReader(path).messages([topic])]


@pytest.mark.zenoh
def test_run_live_foxglove_client_gets_the_logged_steps(tmp_path: Path) -> None:
    """The acceptance test: rths run --live, a Foxglove WebSocket client subscribed to the step
    and event topics, and every step record it decodes equals the run's MCAP record of that
    step, field for field."""
    port = _free_port()
    log = tmp_path / "live.mcap"
    cmd = [*CLI, "run", "-c", str(_run_config(tmp_path)), "--record", str(log), "--live",
           "--live-port", str(port), "--json"]  # fmt: skip
    proc = subprocess.Popen(
        cmd, cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    client = FoxgloveClient(f"ws://127.0.0.1:{port}", topics=(STEP_TOPIC, EVENT_TOPIC))
    try:
        client.start(connect_timeout_s=60.0)
        out, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
        client.close()
    assert proc.returncode == 0, err.decode()[-3000:]
    summary = json.loads(out)
    assert summary["recorder"]["publish_errors"] == 0
    assert "live view: Foxglove" in err.decode()
    assert client.errors == []  # every frame decoded against its advertised schema
    logged = {r["step"]: r for r in _logged(log)}
    got = client.messages(STEP_TOPIC)
    # all of them here; the viewer's path may drop under load (never the loop's), so a floor
    assert len(logged) == 500 and len(got) >= 0.95 * len(logged)
    assert all(r == logged[r["step"]] for r in got)
    assert len({r["step"] for r in got}) == len(got)
    assert all(r["deadline_us"] == 2000.0 for r in got)
    events = client.messages(EVENT_TOPIC)
    assert events and all(e in _logged(log, EVENT_TOPIC) for e in events)
    assert any(e["message"].startswith("completed 500 steps") for e in events)
    live_log = (tmp_path / "live.logs" / "live.log").read_text()
    assert "showing run" in live_log and "records" in live_log


@pytest.mark.zenoh
def test_replay_live_foxglove_client_gets_the_logged_steps(write_log, tmp_path: Path) -> None:
    ev = EventRecord(0, "rig", "FAULT", "NODE_VANISHED", 20, "rig vanished", step=150)
    steps = [fake_step(k, 10**12, miss=k % 50 == 3) for k in range(300)]
    log = write_log("rl.mcap", steps, events=[ev], run_id="rl")
    port = _free_port()
    cmd = [*CLI, "replay", str(log), "--live", "--live-port", str(port), "--delay", "3",
           "--rate", "2", "--json"]  # fmt: skip
    proc = subprocess.Popen(
        cmd, cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    client = FoxgloveClient(f"ws://127.0.0.1:{port}", topics=(STEP_TOPIC, EVENT_TOPIC))
    try:
        client.start(connect_timeout_s=30.0)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        client.close()
    assert proc.returncode == 0, err.decode()[-3000:]
    assert json.loads(out)["published"]["/rths/step"] == 300
    assert client.errors == []
    assert client.messages(STEP_TOPIC) == _logged(log)  # all of them, in order
    assert client.messages(EVENT_TOPIC) == _logged(log, EVENT_TOPIC)
    got = [r for r in client.received if r.topic == STEP_TOPIC]
    assert [r.timestamp_ns for r in got] == [m.log_time for m in LogReader(log).messages()
                                             if m.topic == STEP_TOPIC]  # fmt: skip


@pytest.mark.zenoh
def test_echo_a_replay(write_log, tmp_path: Path, capsys) -> None:
    log = write_log("e.mcap", [fake_step(k, 10**12) for k in range(400)], run_id="erun")
    port = _free_port()
    ep = f"tcp/127.0.0.1:{port}"
    replay = subprocess.Popen(
        [*CLI, "replay", str(log), "--listen", ep, "--loop", "--json"], cwd=tmp_path,
        env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        argv = ["echo", "step", "--replay", "erun", "--connect", ep, "--count", "40", "--json"]
        assert main(argv) == 0
        lines = capsys.readouterr().out.splitlines()
        assert main(["echo", "/rths/step", "--replay", "erun", "--connect", ep, "--count", "3",
                     "--rate", "5"]) == 0  # fmt: skip
        cap = capsys.readouterr()
    finally:
        replay.terminate()
        replay.wait(10)
    logged = {json.loads(m.data)["step"]: m.data.decode() for m in LogReader(log).messages()}
    assert len(lines) == 40
    steps = [json.loads(x)["step"] for x in lines]
    assert all(line == logged[k] for k, line in zip(steps, lines, strict=True))  # as logged
    assert all((b - a) % 400 == 1 for a, b in itertools.pairwise(steps))
    text = " ".join(cap.err.split())
    assert "echoing /rths/step of the replay of run erun (rths_replay/erun/log/step)" in text
    assert "3 of" in text and "dropped by --rate 5/s" in text
    assert cap.out.count("/rths/step step") == 3 and "m/s^2" in cap.out  # tables with units


@pytest.mark.zenoh
def test_echo_a_live_run_until_it_ends(tmp_path: Path, capsys) -> None:
    """No run id: echo finds the run by its supervisor's token, prints its steps as logged,
    and stops when the run ends."""
    port = _free_port()
    ep = f"tcp/127.0.0.1:{port}"
    cfg = _run_config(tmp_path, listen=[ep])
    log = tmp_path / "echo.mcap"
    run = subprocess.Popen(
        [*CLI, "run", "-c", str(cfg), "--record", str(log), "--json"], cwd=tmp_path, env=_env(),
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        rc = main(["echo", "step", "-c", str(cfg), "--json", "--wait", "60"])
        cap = capsys.readouterr()
        run.wait(120)
    finally:
        if run.poll() is None:
            run.kill()
    assert rc == 0 and run.returncode == 0
    msgs = LogReader(log).messages([STEP_TOPIC])
    logged = {json.loads(m.data)["step"]: m.data.decode() for m in msgs}
    lines = cap.out.splitlines()
    assert len(logged) == 500 and len(lines) >= 0.95 * 500  # up before the first tick
    assert all(line == logged[json.loads(line)["step"]] for line in lines)
    assert f"{len(lines)} of {len(lines)} record(s) printed (run ended" in " ".join(cap.err.split())


@pytest.mark.zenoh
def test_echo_finds_a_default_run_without_connect(tmp_path: Path, capsys) -> None:
    """A run on the default ephemeral port announces itself and prints its endpoint; echo
    finds it with no --connect and prints consecutive steps, one line each or one field. The
    run is long enough for the second echo to find it after the first has ended, on a loaded
    machine too."""
    cfg = _run_config(tmp_path, duration_s=8.0, approach_m=300.0)  # the route: 9 s
    run = subprocess.Popen(
        [*CLI, "run", "-c", str(cfg), "--record", str(tmp_path / "a.mcap")], cwd=tmp_path,
        env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        rc1 = main(["echo", "/rths/step", "--count", "20", "--compact", "--wait", "60"])
        one = capsys.readouterr()
        rc2 = main(["echo", "step", "--field", "u_ss", "-n", "3", "--wait", "60"])
        two = capsys.readouterr()
        _, err = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
    assert rc1 == 0 and rc2 == 0 and run.returncode == 0
    lines = one.out.splitlines()
    steps = [int(x.split(",")[0].removeprefix("step=")) for x in lines]
    assert len(lines) == 20 and steps == list(range(steps[0], steps[0] + 20))
    assert all(", u_ss=" in x and " m/s^2, " in x for x in lines)
    assert "20 of 20 record(s) printed (count" in " ".join(one.err.split())
    values = two.out.splitlines()
    assert len(values) == 3 and all(
        v.endswith(" m") and float(v[:-2]) == float(v[:-2]) for v in values
    )
    assert "records on Zenoh at tcp/127.0.0.1:" in " ".join(err.split())
    assert not list(Path(os.environ["RTHS_RUNS_DIR"]).glob("*.json"))  # removed at the end


def test_bad_input_exits_2(tmp_path: Path, capsys) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        taken = busy.getsockname()[1]
        cases = [
            (["echo", "bogus", "--replay", "x", "--connect", "tcp/127.0.0.1:1"],
             "unknown topic 'bogus'; the record topics are /rths/step, /rths/event, /rths/status"),
            (["echo", "step", "--wait", "0"], "no run is announced on this machine"),
            (["echo", "step", "--replay", "r"], "a replay is not announced on this machine"),
            (["live", "--replay", "r"], "a replay is not announced on this machine"),
            (["echo", "step", "--field", "nope", "--wait", "0"],
             "--field 'nope': /rths/step records have no field 'nope'"),
            (["live", "--run-id", "a"], "zenoh.listen has port 0"),
            (["echo", "step", "--run-id", "a/b", "--connect", "tcp/127.0.0.1:1"],
             "--run-id: invalid run id"),
            (["echo", "step", "--run-id", "a", "--replay", "b", "--connect", "tcp/127.0.0.1:1"],
             "give --run-id or --replay, not both"),
            (["echo", "step", "--rate", "0", "--replay", "b", "--connect", "tcp/127.0.0.1:1"],
             "--rate must be a positive number"),
            (["live", "--run-id", "a", "--connect", "tcp/127.0.0.1:1", "--port", str(taken)],
             f"cannot serve the live view on 127.0.0.1:{taken}"),
            (["run", "--live", "--no-record", "--duration", "0.1"],
             "--live shows the records the run logs and publishes: drop --no-record"),
        ]  # fmt: skip
        for argv, message in cases:
            assert main(argv) == 2, argv
            assert message in _err(capsys), argv
        log = tmp_path / "never.mcap"
        cfg = _run_config(tmp_path)
        argv = ["run", "-c", str(cfg), "--record", str(log), "--live", "--live-port", str(taken)]
        assert main(argv) == 2
        assert "the live view server exited" in _err(capsys)
        assert not log.exists()  # refused before the log was created
