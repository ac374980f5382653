"""Builders of synthetic rths logs for the tests of the log tools and their commands.

- ``make_log(n_steps, ...)``: a complete log of :func:`fake_step` records, an event and
  statuses;
- ``write_log(name, steps, ...)``: a log of exactly the given step records;
- ``physics_run(n_steps, ...)``: the loop's three steps run offline (``run_chain``) on the
  simply supported bridge, as step records with the run's ``config.json`` attached, as a live
  run of that configuration records them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pytest

from daemon.log.recorder import Attachment, Recorder
from messages.records import META_RT, EventRecord, StatusRecord, StepRecord

DT_NS = 2_000_000


def fake_step(k: int, mono0: int, *, miss: bool = False, lat_us: float = 400.0) -> StepRecord:
    """A plausible step record with signals that depend on k (so each is distinct)."""
    t = k * 0.002
    s = math.sin(2 * math.pi * 1.3 * t)
    return StepRecord(
        step=k, t=t, tick_ns=mono0 + k * DT_NS, deadline_miss=miss, held=miss,
        consecutive_misses=1 if miss else 0, f_ss_applied=800.0 * s, wake_late_us=2.0,
        r=1e-4 * s, u_ss=5e-3 * s, a_body=0.3 * s, v_body=0.02 * s, v_bogie=-0.01 * s,
        x_t=5e-3 * s, v_t=0.03 * s, u_c=5.1e-3 * s, x_m=4.9e-3 * s, v_m=0.03 * s,
        a0=1.0 + 1e-5 * k, a1=0.025, a2=3e-4, f_ss=None if miss else 800.0 * s,
        current_cmd=1.0, current=0.9, stroke_velocity=0.03 * s, rig_flags=0,
        lat_numerical_us=lat_us / 4, lat_controller_us=lat_us / 4, lat_rig_us=lat_us / 4,
        lat_return_us=lat_us / 4, lat_step_us=None if miss else lat_us,
        compute_numerical_us=50.0, compute_controller_us=20.0, compute_rig_us=10.0,
    )  # fmt: skip


@pytest.fixture
def fake_steps() -> Callable[..., list[StepRecord]]:
    """``fake_steps(n, k300={"u_ss": 1.0}, ...)``: :func:`fake_step` records 0 … n−1, with
    the fields given for step ``k<i>`` replaced."""

    def build(n: int, **changes_at: dict[str, Any]) -> list[StepRecord]:
        out = [fake_step(k, 10**12) for k in range(n)]
        for key, ch in changes_at.items():
            i = int(key.removeprefix("k"))
            out[i] = dataclasses.replace(out[i], **ch)
        return out

    return build


LogFactory = Callable[..., Path]


@pytest.fixture
def make_log(tmp_path: Path) -> LogFactory:
    """``make_log(n_steps, chunk_size=..., name=...)`` → path of a complete log."""

    def build(
        n_steps: int = 1000,
        *,
        chunk_size: int = 8 * 1024,
        name: str = "run.mcap",
        latencies: list[float] | None = None,
        misses: frozenset[int] = frozenset(),
    ) -> Path:
        path = tmp_path / name
        rec = Recorder(path, run_id="test-run", chunk_size=chunk_size, queue_size=2 * n_steps + 10)
        rec.start(
            metadata={META_RT: {"sched_fifo": False, "mlockall": False, "affinity": [1]}},
            attachments=[
                Attachment("config.json", b'{"loop": {"rate_hz": 500.0}, "numerical": '
                           b'{"backend": "physics"}}'),
                Attachment("model.json", b'{"format": "rths-model"}'),
            ],
        )  # fmt: skip
        m0 = rec.mono0_ns
        rec.add_event(EventRecord(m0, "supervisor", "INFO", "NONE", 0, "run started", step=0))
        for k in range(n_steps):
            lat = latencies[k] if latencies is not None else 400.0 + (k % 13)
            assert rec.add_step(fake_step(k, m0, miss=k in misses, lat_us=lat))
            if k % 250 == 0:
                rec.add_status(
                    StatusRecord(m0 + k * DT_NS, "rig", "RUNNING", k, k // 250,
                                 {"TRUNCATED": k // 250}, 12.0)
                )  # fmt: skip
        rec.add_event(
            EventRecord(m0 + n_steps * DT_NS, "rig", "INTERLOCK", "INTERLOCK_STROKE", 30,
                        "stroke limit", step=n_steps - 1, value=0.051)
        )  # fmt: skip
        stats = rec.finish({"aborted": True, "reason": "INTERLOCK_STROKE", "exit_code": 5})
        assert stats.error is None and stats.steps_written == n_steps
        return path

    return build


WriteLog = Callable[..., Path]


@pytest.fixture
def write_log(tmp_path: Path) -> WriteLog:
    """``write_log(name, steps, *, attachments=(), events=())`` → path of a complete log.

    Step k and an event of step k are logged at ``log_time`` = recorder start + k·2 ms.
    """

    def build(
        name: str,
        steps: Sequence[StepRecord],
        *,
        attachments: Sequence[Attachment] = (),
        events: Sequence[EventRecord] = (),
        run_id: str = "test-run",
    ) -> Path:
        path = tmp_path / name
        rec = Recorder(path, run_id=run_id, chunk_size=8 * 1024, queue_size=len(steps) + 10)
        rec.start(attachments=list(attachments))
        for e in events:  # at the time of their step
            assert rec.add_event(e, log_time_ns=rec.wall0_ns + (e.step or 0) * DT_NS)
        for st in steps:
            assert rec.add_step(st, log_time_ns=rec.wall0_ns + st.step * DT_NS)
        stats = rec.finish({"aborted": False, "reason": "", "exit_code": 0})
        assert stats.error is None and stats.steps_written == len(steps)
        return path

    return build


_CONTROLLER = ("x_t", "v_t", "u_c", "a0", "a1", "a2")
_RIG = ("x_m", "v_m", "f_ss", "current_cmd", "current")


def chain_steps(cfg: Any, n_steps: int, mono0: int = 10**12) -> list[StepRecord]:
    """Step records of ``run_chain(cfg, n_steps)``: what a live run with no misses records."""
    from daemon.loop.chain import run_chain

    res = run_chain(cfg, n_steps)
    out = []
    for k in range(n_steps):
        u, a, vb, vg = (float(x) for x in res.outputs[k])
        x_t, v_t, u_c, a0, a1, a2 = (float(getattr(res, n)[k]) for n in _CONTROLLER)
        x_m, v_m, f, i_cmd, i = (float(getattr(res, n)[k]) for n in _RIG)
        sv, flags = v_m, int(res.flags[k])
        out.append(
            StepRecord(
                step=k, t=float(res.time[k]), tick_ns=mono0 + k * DT_NS, deadline_miss=False,
                held=False, consecutive_misses=0, f_ss_applied=f, r=float(res.r[k]), u_ss=u,
                a_body=a, v_body=vb, v_bogie=vg, x_t=x_t, v_t=v_t, u_c=u_c, x_m=x_m, v_m=v_m,
                a0=a0, a1=a1, a2=a2, f_ss=f, current_cmd=i_cmd, current=i, stroke_velocity=sv,
                rig_flags=int(flags), lat_step_us=400.0 + k % 7,
            )
        )  # fmt: skip
    return out


def physics_config(**sections: dict[str, Any]) -> Any:
    """The default configuration on the simply supported bridge (fast to build), with the
    physics backend (the default is the bundled LSTM, trained for the suspension bridge)."""
    from daemon.config.root import RthsConfig, config_from_mapping

    d = RthsConfig().model_dump(mode="json")
    d["bridge"]["kind"] = "simply_supported"
    d["numerical"]["backend"] = "physics"
    for name, values in sections.items():
        d[name] = d[name] | values
    return config_from_mapping(d)


PhysicsRun = Callable[..., tuple[Path, list[StepRecord]]]


@pytest.fixture
def physics_run(write_log: WriteLog) -> PhysicsRun:
    """``physics_run(n_steps, name=..., edit=None, sections=None)`` → (log, its step records).

    ``edit(records)`` may change the records (in place) before they are written; ``sections``
    overrides configuration sections (``{"numerical": {"backend": "lstm", ...}}``).
    """

    def build(
        n_steps: int = 400,
        *,
        name: str = "physics.mcap",
        edit: Callable[[list[StepRecord]], None] | None = None,
        sections: dict[str, dict[str, Any]] | None = None,
        attachments: Sequence[Attachment] = (),
    ) -> tuple[Path, list[StepRecord]]:
        cfg = physics_config(**(sections or {}))
        steps = chain_steps(cfg, n_steps)
        if edit is not None:
            edit(steps)
        att = [Attachment("config.json", cfg.model_dump_json().encode()), *attachments]
        return write_log(name, steps, attachments=att), steps

    return build


@pytest.fixture
def bad_logs(tmp_path: Path) -> dict[str, Path]:
    """Files that are not rths logs: ``text`` (not MCAP), ``foreign`` (another program's MCAP),
    ``missing`` (no such file)."""
    from mcap.writer import Writer

    text = tmp_path / "text.mcap"
    text.write_text("not a log")
    foreign = tmp_path / "foreign.mcap"
    with foreign.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="other")
        cid = w.register_channel("/imu", "json", w.register_schema("Imu", "jsonschema", b"{}"))
        w.add_message(cid, 1, b"{}", 1)
        w.finish()
    return {"text": text, "foreign": foreign, "missing": tmp_path / "missing.mcap"}
