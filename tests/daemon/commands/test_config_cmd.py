"""``rths config check`` (the checks of ``rths run``, starting nothing) and ``config show``."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import pytest

from daemon.cli import main
from daemon.config.root import RthsConfig


def _err(capsys: pytest.CaptureFixture[str]) -> str:
    return " ".join(capsys.readouterr().err.split())


def test_check_applies_the_checks_of_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["config", "check"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "ok bundled defaults: the checks of rths run pass" in out
    assert "5,000 steps of 2 ms (10 s)" in out and "runs/{run_id}.mcap" in out
    assert not (tmp_path / "runs").exists()  # nothing was created
    # what loading alone accepts and a run refuses: a missing model folder, a run longer than
    # the route, a listen port in use
    f = tmp_path / "c.toml"
    f.write_text(f'[numerical]\nmodel = "{tmp_path / "none"}"\n[loop]\nduration_s = 60.0\n')
    assert main(["config", "check", "-c", str(f)]) == 2
    err = _err(capsys)
    assert "numerical.model" in err and "no such model folder" in err
    assert "loop.duration_s = 60.0: longer than the route" in err
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        f.write_text(f'[zenoh]\nlisten = ["tcp/127.0.0.1:{port}"]\n')
        assert main(["config", "check", "-c", str(f)]) == 2
        assert str(port) in _err(capsys)


def test_check_names_the_option_a_value_came_from(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    for cmd in (["config", "check"], ["run"]):
        assert main([*cmd, "--duration", "99"]) == 2
        err = _err(capsys)
        assert "invalid configuration bundled defaults with --duration 99:" in err
        assert "--duration (loop.duration_s) = 99.0: longer than the route" in err
    f = tmp_path / "c.toml"
    f.write_text("[loop]\nduration_s = 99.0\n")
    assert main(["config", "check", "-c", str(f)]) == 2
    err = _err(capsys)
    assert f"invalid configuration {f}:" in err and " loop.duration_s = 99.0" in err
    assert "--duration" not in err
    assert main(["config", "check", "--record", str(tmp_path / "x.txt")]) == 2
    assert "--record (record.path) = " in _err(capsys)


def test_record_and_no_record_together_are_refused(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    for cmd in (["run"], ["config", "check"]):
        assert main([*cmd, "--record", str(tmp_path / "x.mcap"), "--no-record"]) == 2
        err = _err(capsys)
        assert f"--record {tmp_path / 'x.mcap'} and --no-record contradict each other" in err
    assert not list(tmp_path.iterdir())
    assert main(["config", "check", "--no-record"]) == 0
    assert "not recorded" in capsys.readouterr().out


def test_check_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "check", "--duration", "2", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["ok"] is True and d["steps"] == 1000 and d["route_steps"] >= 1000
    assert d["log_bytes"] == 1000 * 300 + (1 << 20) and d["free_bytes"] > 0
    assert d["source"] == "bundled defaults with --duration 2"


def test_show_lists_every_setting_with_its_unit(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from daemon.commands.console import console

    monkeypatch.setattr(console, "_width", 160)
    assert main(["config", "show"]) == 0
    rows = {}
    for line in capsys.readouterr().out.splitlines():
        cells = [c.strip() for c in line.split("│")[1:-1]]
        if len(cells) == 3:
            rows.setdefault(cells[0], cells[1:])
    assert rows["car_body_mass"] == ["43862.0", "kg"]
    assert rows["duration_s"] == ["10.0", "s"]
    assert rows["rate_hz"] == ["None", "Hz"]
    assert rows["speed_kmh"] == ["250.0", "km/h"]
    assert rows["hertz_coefficient"][1] == "m/N^(2/3)"
    assert rows["c0b"] == ["10000.0", "N·s/(m·A)"]
    assert rows["kind"][1] == ""  # a choice has no unit
    assert "[loop]" in rows and "[vehicle]" in rows
    assert main(["config", "show", "--json"]) == 0  # the JSON stays the configuration alone
    assert json.loads(capsys.readouterr().out) == RthsConfig().model_dump(mode="json")


def test_unit_of_reads_the_descriptions() -> None:
    from daemon.config.describe import unit_of

    cases = {
        "train speed (km/h)": "km/h",
        "length of a run (s of simulated time)": "s",
        "loss weight of u_ss (normalised units, -)": "-",
        "steps per TBPTT chunk (steps, 2 ms each)": "steps",
        "output (loop) rate (Hz)": "Hz",
        "G of P = (δ/G)^1.5 (m/N^(2/3)), 4.57e-8·R^-0.149": "m/N^(2/3)",
        "largest change of (a0, a1, a2) per sample ((-), (s), (s²))": "-, s, s²",
        "white noise (m rms); benchmark 1.6e-5": "m rms",
        "worker threads (ZENOH_RUNTIME)": "",
        "the rig's UDP port": "",
    }
    assert {d: unit_of(d) for d in cases} == cases
