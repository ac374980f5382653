"""``rths replay`` (Zenoh and --resimulate) and ``rths diff`` through the real CLI entry point."""

from __future__ import annotations

import dataclasses
import json
import threading
from pathlib import Path

import pytest

from daemon.cli import main
from messages.records import EventRecord


def _err(capsys: pytest.CaptureFixture[str]) -> str:
    return " ".join(capsys.readouterr().err.split())


def test_resimulate_json_and_table(physics_run, capsys) -> None:
    path, _ = physics_run(250)
    assert main(["replay", str(path), "--resimulate", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["exact"] is True and d["steps"] == 250 and d["max_abs"] == 0.0
    assert d["signals"]["u_ss"]["first_diff_step"] is None and d["backend"] == "physics"

    def edit(steps: list) -> None:
        steps[99] = dataclasses.replace(steps[99], f_ss_applied=steps[99].f_ss_applied - 300.0)

    changed, _ = physics_run(250, name="changed.mcap", edit=edit)
    assert main(["replay", str(changed), "--resimulate"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "250 of 250 steps re-simulated" in out and "largest deviation" in out
    assert main(["replay", str(changed), "--resimulate", "--json", "--tolerance", "1e-15"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["exact"] is False and d["signals"]["a_body"]["first_diff_step"] == 100
    assert d["signals"]["r"]["identical"] is True


def test_diff(make_log, write_log, fake_steps, capsys) -> None:
    a = make_log(600)
    assert main(["diff", str(a), str(a), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["identical"] is True and d["common"] == 600
    b = write_log("b.mcap", fake_steps(600, k7={"x_m": 1.0}))
    assert main(["diff", str(a), str(b), "--json", "--timing"]) == 1  # differ: 1, as cmp
    d = json.loads(capsys.readouterr().out)
    assert d["signals"]["x_m"]["first_diff_step"] == 7 and "lat_step_us" in d["signals"]
    assert d["identical"] is False
    assert main(["diff", str(a), str(b), "--signals", "x_m,u_ss"]) == 1
    out = " ".join(capsys.readouterr().out.split())
    assert "differ: first at step 7" in out and "a_body" not in out
    # within the tolerance: 0 (x_m at step 7 is off by 1 m minus a few mm)
    assert main(["diff", str(a), str(b), "--signals", "x_m", "--tolerance", "1.1"]) == 0
    assert main(["diff", str(a), str(b), "--signals", "x_m", "--tolerance", "0.5"]) == 1
    capsys.readouterr()


def test_diff_lists_the_steps_one_log_holds(write_log, fake_steps, capsys) -> None:
    steps = fake_steps(600)
    a = write_log("a.mcap", steps)
    keep = [s for s in steps if not (100 <= s.step < 110 or s.step == 300) and s.step < 550]
    b = write_log("b.mcap", keep)
    assert main(["diff", str(a), str(b), "--json"]) == 1  # the signals agree, the steps do not
    d = json.loads(capsys.readouterr().out)
    assert d["only_a"] == 61 and d["only_b"] == 0
    assert d["only_a_steps"] == [[100, 109], [300, 300], [550, 599]] and d["only_b_steps"] == []
    assert main(["diff", str(a), str(b)]) == 1
    out = capsys.readouterr().out
    assert "61: 100–109, 300, 550–599" in " ".join(out.split())
    assert "the signals agree but the logs hold different steps" in " ".join(out.split())


def test_diff_table_fits_100_columns(make_log, write_log, fake_steps, capsys, monkeypatch) -> None:
    monkeypatch.setenv("COLUMNS", "100")
    from daemon.commands.console import console

    monkeypatch.setattr(console, "_width", 100)
    a = make_log(300)
    b = write_log("b.mcap", fake_steps(300, k7={"x_m": 1.0}))
    assert main(["diff", str(a), str(b), "--timing"]) == 1
    lines = capsys.readouterr().out.splitlines()
    assert max(len(line) for line in lines) <= 100
    table = [line for line in lines if line.startswith("│")]
    names = [line.split("│")[1].strip() for line in table]
    assert "stroke_velocity" in names and "compute_controller_us" in names  # nothing cut
    assert all("…" not in line for line in table)


def test_bad_input_exits_2(make_log, bad_logs, capsys) -> None:
    log = str(make_log(100))
    cases = [
        (["replay", str(bad_logs["text"])], "not an MCAP file"),
        (["replay", str(bad_logs["foreign"]), "--resimulate"], "not an rths log"),
        (["replay", log, "--topics", "/nope"], "unknown topic(s) /nope"),
        (["replay", log, "--exclude-topics", "/nope"], "unknown topic(s) /nope"),
        (["replay", log, "--rate", "0"], "--rate must be a positive number"),
        (["replay", log, "--start-offset", "100"], "outside the log"),
        (["replay", log, "--listen", "bogus"], "not PROTOCOL/ADDRESS"),
        (["replay", log, "--connect", "foo/bar"], "Unicast not supported for foo"),
        (["diff", log, str(bad_logs["missing"])], "no such log file"),
        (["diff", str(bad_logs["foreign"]), log], "not an rths log"),
        (["diff", log, log, "--signals", "nope"], "unknown step signal 'nope'"),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        assert message in _err(capsys), argv


@pytest.mark.zenoh
def test_replay_over_zenoh(write_log, fake_steps, capsys) -> None:
    from daemon.transport.session import open_session, resolve_listen, zenoh_config
    from daemon.transport.settings import ZenohConfig

    ev = EventRecord(0, "rig", "FAULT", "NODE_VANISHED", 20, "rig vanished", step=150)
    log = write_log("z.mcap", fake_steps(200), events=[ev], run_id="zrun")
    ep = resolve_listen(["tcp/127.0.0.1:0"])
    got: list[tuple[str, dict]] = []
    lock = threading.Lock()

    def on_sample(s) -> None:
        with lock:
            got.append((str(s.key_expr), json.loads(s.payload.to_bytes())))

    with (
        open_session(zenoh_config(ZenohConfig(), ep)) as session,
        session.declare_subscriber("rths_replay/zrun/log/*", on_sample),
    ):
        argv = ["replay", str(log), "--connect", ep[0], "--wait-subscribers", "10",
                "--rate", "4", "--exclude-topics", "/rths/status", "--json"]  # fmt: skip
        assert main(argv) == 0
        d = json.loads(capsys.readouterr().out)
    assert d["published"] == {"/rths/event": 1, "/rths/step": 200} and d["total"] == 201
    steps = [m["step"] for k, m in got if k == "rths_replay/zrun/log/step"]
    assert steps == list(range(200))
    events = [m for k, m in got if k == "rths_replay/zrun/log/event"]
    assert [e["reason"] for e in events] == ["NODE_VANISHED"]
    # the event, logged at step 150's time, arrives among the steps in log-time order
    i_ev = next(i for i, (k, _) in enumerate(got) if k.endswith("/event"))
    assert got[i_ev - 1][1]["step"] in (149, 150) and got[i_ev + 1][1]["step"] in (150, 151)
    assert d["wall_s"] >= 199 * 0.002 / 4


@pytest.mark.zenoh
def test_keys_on_a_terminal(write_log, fake_steps) -> None:
    """--start-paused on a TTY: s steps one message each, q quits (stdin is a pseudo-terminal)."""
    import os
    import pty
    import subprocess
    import sys
    import time

    log = write_log("k.mcap", fake_steps(300))
    master, slave = pty.openpty()
    cmd = ["replay", str(log), "--start-paused", "--json", "--topics", "/rths/step"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "daemon.cli", *cmd],
        stdin=slave,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=Path(__file__).resolve().parents[3],
    )
    os.close(slave)
    try:
        err = b""
        deadline = time.monotonic() + 60
        while b"q = quit" not in err and time.monotonic() < deadline:  # keys are read now
            chunk = os.read(proc.stderr.fileno(), 4096)  # type: ignore[union-attr]
            if not chunk:  # it exited
                break
            err += chunk
        for key in (b"s", b"s", b"s", b"q"):
            os.write(master, key)
            time.sleep(0.2)
        out, _ = proc.communicate(timeout=30)
    finally:
        os.close(master)
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    d = json.loads(out)
    assert d["published"] == {"/rths/step": 3} and d["stopped"] is True
