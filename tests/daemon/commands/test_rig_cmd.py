"""rths rig list and rths rig-emulator from the command line."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from daemon.cli import main
from daemon.rig.registry import BACKENDS

ROOT = Path(__file__).resolve().parents[3]


def test_rig_list_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["rig", "list", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (
        [b["name"] for b in out["backends"]] == list(BACKENDS) == ["virtual", "udp", "openfresco"]
    )
    udp = next(b for b in out["backends"] if b["name"] == "udp")
    keys = {f["key"]: f for f in udp["settings"]}
    assert keys["rig.udp.reply_timeout_ms"]["default"] == 1.5
    assert "(ms)" in keys["rig.udp.reply_timeout_ms"]["description"]
    lim = {f["key"]: f["default"] for f in out["interlock"]}
    assert lim["rig.interlock.watchdog_steps"] == 5 and lim["rig.interlock.stroke_max_m"] == 0.05
    of = {f["key"]: f["default"] for f in out["backends"][2]["settings"]}
    assert of["rig.openfresco.control.current"] == "force" and of["rig.openfresco.daq.v_m"] == "vel"


@pytest.mark.parametrize("width", [80, 120])
def test_rig_list_table_shows_every_key_in_full(
    width: int, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from daemon.commands import console as con
    from daemon.rig.registry import describe_backends, describe_interlocks

    monkeypatch.setattr(con.console, "width", width)
    assert main(["rig", "list"]) == 0
    out = capsys.readouterr().out
    assert "…" not in out
    rows = [line for line in out.splitlines() if line.startswith("│")]
    assert rows and all(line.rstrip().endswith("│") for line in rows)  # nothing cropped
    keys = [f["key"] for b in describe_backends() for f in b["settings"]]
    keys += [f["key"] for f in describe_interlocks()]
    for key in keys:
        assert key in out, key
    for text in ("virtual", "openfresco", "[rig.interlock]", "(A)"):
        assert text in out


@pytest.mark.parametrize(
    "args",
    [
        ["--protocol", "serial"],
        ["--loss", "1.5"],
        ["--latency-ms", "-1"],
        ["--port", "70000"],
        ["--watchdog-ms", "0"],
        ["--fifo-priority", "0"],
        ["--fifo-priority", "100"],
    ],
)
def test_rig_emulator_bad_options_exit_2(
    args: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["rig-emulator", *args]) == 2
    assert "error" in capsys.readouterr().err


def test_rig_emulator_port_in_use_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    try:
        assert main(["rig-emulator", "--port", str(s.getsockname()[1])]) == 2
        assert "cannot listen" in capsys.readouterr().err
    finally:
        s.close()


def test_rig_emulator_serves_and_reports_json() -> None:
    argv = ["rig-emulator", "--port", "0", "--duration-s", "0.3", "--protocol", "openfresco"]
    proc = subprocess.run(
        [sys.executable, "-m", "daemon.cli", *argv, "--json"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    first, last = proc.stdout.strip().splitlines()[0], proc.stdout.strip().splitlines()[-1]
    assert first.startswith("listening on openfresco tcp 127.0.0.1:")
    rep = json.loads(last)
    assert rep["protocol"] == "openfresco" and rep["sessions"] == 0 and rep["trips"] == 0


def test_rig_emulator_serves_at_sched_fifo_where_permitted() -> None:
    """--fifo-priority: the serving threads at SCHED_FIFO where the machine permits it, else
    said, and served at normal priority (the emulator still serves)."""
    import os

    from daemon.loop.rt import rt_rights

    argv = ["rig-emulator", "--port", "0", "--duration-s", "3", "--fifo-priority", "60"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "daemon.cli", *argv], cwd=ROOT, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert proc.stdout is not None and proc.stderr is not None
        assert proc.stdout.readline().startswith("listening on udp")
        assert proc.stdout.readline().startswith("ready:")
        reset = getattr(os, "SCHED_RESET_ON_FORK", 0)

        def policy_now() -> int:
            return os.sched_getscheduler(proc.pid) & ~reset

        deadline = time.monotonic() + 2.0
        while policy_now() != os.SCHED_FIFO and time.monotonic() < deadline:
            time.sleep(0.01)
        policy = policy_now()
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    if rt_rights().max_fifo >= 60:
        assert policy == os.SCHED_FIFO and "serving at SCHED_FIFO 60" in err
    else:
        assert policy != os.SCHED_FIFO and "--fifo-priority 60: not applied" in err


def test_rig_check_against_the_emulator_and_with_nothing_there(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from daemon.config.root import RthsConfig
    from daemon.rig.emulator import RigEmulator

    emu = RigEmulator(RthsConfig(), "udp", port=0)
    with emu:
        port = emu.address[1]
        cfg = tmp_path / "rig.toml"
        cfg.write_text(f'[rig]\nbackend = "udp"\n[rig.udp]\nport = {port}\n')
        assert main(["rig", "check", "-c", str(cfg), "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["endpoint"] == f"udp 127.0.0.1:{emu.address[1]}"
        assert out["status"] == "SAFE_STATE" and out["x_m"] == 0.0
        assert 0.0 < out["round_trip_s"] <= 2e-3  # within the loop's deadline, else refused
        assert emu.stats.probes >= 1 and emu.stats.commands == 0  # nothing moved
    assert main(["rig", "check", "-c", str(cfg)]) == 3  # the emulator is gone
    err = " ".join(capsys.readouterr().err.split())  # the console wraps long lines
    assert "Connection refused" in err and f":{port}" in err


def test_rig_check_of_an_openfresco_server_gives_its_round_trip(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from daemon.config.root import RthsConfig
    from daemon.rig.emulator import RigEmulator
    from messages.openfresco import Action

    emu = RigEmulator(RthsConfig(), "openfresco", port=0)
    with emu:
        port = emu.address[1]
        cfg = tmp_path / "rig.toml"
        cfg.write_text(f'[rig]\nbackend = "openfresco"\n[rig.openfresco]\nport = {port}\n')
        assert main(["rig", "check", "-c", str(cfg), "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["endpoint"] == f"openfresco tcp 127.0.0.1:{port}"
        assert out["x_m"] == 0.0
        assert 0.0 < out["round_trip_s"] <= 2e-3  # within the loop's deadline, else refused
        assert emu.stats.by_action[Action.GET_DAQ_RESPONSE] >= 1
        assert emu.stats.commands == 0  # nothing moved


def test_rig_emulator_listens_before_it_builds_the_rig_model() -> None:
    """The socket is open before the rig model's kernels compile or load: the listening line
    comes first, a client that connects then is queued and served once the model is ready."""
    argv = ["rig-emulator", "--port", "0", "--duration-s", "0.3", "--protocol", "openfresco"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "daemon.cli", *argv, "--json"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,  # one stream: the order the lines were written in
        text=True,
    )
    assert proc.stdout is not None
    first = proc.stdout.readline()
    m = re.match(r"listening on openfresco tcp 127\.0\.0\.1:(\d+)$", first.strip())
    assert m, first
    client = socket.create_connection(("127.0.0.1", int(m.group(1))), timeout=30)
    # the rest through the same buffered reader: readline() may have read past the first line
    # (communicate(timeout=...) reads the pipe itself and would lose what it holds)
    killer = threading.Timer(120.0, proc.kill)
    killer.start()
    try:
        rest = proc.stdout.read()
        proc.wait()
    finally:
        killer.cancel()
        client.close()
    assert proc.returncode == 0, rest
    lines = rest.strip().splitlines()
    preparing = [i for i, line in enumerate(lines) if line.startswith("preparing the rig")]
    ready = [i for i, line in enumerate(lines) if line.startswith("ready: serving")]
    assert len(preparing) == len(ready) == 1 and preparing < ready, (first, rest)
    assert json.loads(lines[-1])["sessions"] == 1  # the client that connected while it prepared
