"""The example configurations in deploy/ load, and keep their promises."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from daemon.config.root import load_config
from daemon.store.model import bundled_model_path, resolve_model_path
from daemon.transport.security import non_loopback
from substructures.controller.ats import Ats

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


def test_multihost_example_is_tls_with_access_control_through_a_router() -> None:
    cfg = load_config(DEPLOY / "multihost.toml")
    z = cfg.zenoh
    assert z.mode == "client" and z.routers and all(ep.startswith("tls/") for ep in z.routers)
    assert z.tls.enabled and z.tls.mutual and z.tls.verify_name
    assert z.access_control.enabled and "router" in z.access_control.common_names
    assert non_loopback(z.listen) == [] and z.node_listen == []  # client mode: nothing listens
    assert not z.multicast_scouting
    assert cfg.loop.hang_limit <= 22 and cfg.loop.abort_consecutive <= 25  # ≤ 50 ms at 500 Hz
    assert "rig" not in cfg.loop.spawn


def test_the_1_khz_bench_is_bench_toml_at_1_ms_with_its_step_counts_doubled() -> None:
    base, fast = load_config(DEPLOY / "bench.toml"), load_config(DEPLOY / "bench-1khz.toml")
    assert fast.step_dt == fast.tick_period == fast.deadline == 0.001 and fast.loop.rate_hz is None
    # the same physics sub-step (0.2 ms) as the 500 Hz default
    assert fast.step_dt / fast.simulation.substeps == pytest.approx(
        base.step_dt / base.simulation.substeps
    )
    assert resolve_model_path(fast.numerical.model, fast.step_dt) == bundled_model_path("1khz")
    # counted in steps: the same time at twice the rate (50 ms without a fresh force)
    assert fast.loop.abort_consecutive == 50 and fast.loop.hang_limit == 44
    assert fast.loop.abort_consecutive * fast.step_dt == base.loop.abort_consecutive * base.step_dt
    assert fast.loop.hang_limit * fast.step_dt == base.loop.hang_limit * base.step_dt
    assert fast.rig.interlock.watchdog_steps * fast.step_dt == pytest.approx(
        base.rig.interlock.watchdog_steps * base.step_dt
    )
    # in seconds: unchanged
    for name in ("ratio_window_s", "abort_ratio", "safe_stop_ramp_s", "duration_s"):
        assert getattr(fast.loop, name) == getattr(base.loop, name), name
    assert fast.controller == base.controller and fast.rt == base.rt
    assert fast.zenoh == base.zenoh and fast.rig.law == base.rig.law
    # the ATS window keeps its 125 rows and its per-second rate limits
    ats, ats500 = Ats(fast.controller.ats, fast.step_dt), Ats(base.controller.ats, base.step_dt)
    assert (ats.thinning, ats.q) == (8, ats500.q) == (8, 125)


def test_the_2_khz_bench_is_bench_toml_at_half_a_ms_with_its_step_counts_quadrupled() -> None:
    base, fast = load_config(DEPLOY / "bench.toml"), load_config(DEPLOY / "bench-2khz.toml")
    assert fast.step_dt == fast.tick_period == fast.deadline == 0.0005 and fast.loop.rate_hz is None
    # 0.2 ms does not divide 0.5 ms: the physics sub-step is 0.25 ms
    assert fast.step_dt / fast.simulation.substeps == pytest.approx(0.00025)
    assert resolve_model_path(fast.numerical.model, fast.step_dt) == bundled_model_path("2khz")
    # counted in steps: the same time at four times the rate (50 ms without a fresh force)
    assert fast.loop.abort_consecutive == 100 and fast.loop.hang_limit == 88
    assert fast.loop.abort_consecutive * fast.step_dt == base.loop.abort_consecutive * base.step_dt
    assert fast.loop.hang_limit * fast.step_dt == base.loop.hang_limit * base.step_dt
    assert fast.rig.interlock.watchdog_steps * fast.step_dt == pytest.approx(
        base.rig.interlock.watchdog_steps * base.step_dt
    )
    # in seconds: unchanged
    for name in ("ratio_window_s", "abort_ratio", "safe_stop_ramp_s", "duration_s"):
        assert getattr(fast.loop, name) == getattr(base.loop, name), name
    assert fast.controller == base.controller and fast.rt == base.rt
    assert fast.zenoh == base.zenoh and fast.rig.law == base.rig.law
    # everything else is the 1 kHz bench's but the spin, a smaller share of the period: the
    # clock's spin and the ring's compute on one core stay under the kernel's RT bandwidth
    khz = load_config(DEPLOY / "bench-1khz.toml")
    assert fast.loop.spin_us < khz.loop.spin_us
    assert fast.loop.spin_us * 1e-6 / fast.tick_period <= khz.loop.spin_us * 1e-6 / khz.tick_period
    assert fast.loop.spawn == khz.loop.spawn and fast.loop.link == khz.loop.link
    # the ATS window keeps its 125 rows and its per-second rate limits
    ats, ats500 = Ats(fast.controller.ats, fast.step_dt), Ats(base.controller.ats, base.step_dt)
    assert (ats.thinning, ats.q) == (16, ats500.q) == (16, 125)


def test_every_example_config_loads() -> None:
    for path in sorted(DEPLOY.glob("*.toml")):
        load_config(path)


def test_rig_examples_aim_at_the_emulators_defaults_with_lab_limits() -> None:
    from daemon.loop.chain import run_chain
    from daemon.rig.emulator import DEFAULT_PORTS

    for name, backend in (("rig-udp.toml", "udp"), ("rig-openfresco.toml", "openfresco")):
        cfg = load_config(DEPLOY / name)
        rig = cfg.rig
        assert rig.backend == backend and rig.law_timing == "causal"
        own = getattr(rig, backend)
        assert own.host == "127.0.0.1" and own.port == DEFAULT_PORTS[backend]
        assert own.reply_timeout_ms < cfg.deadline * 1e3  # a reply within the step
        lim = rig.interlock
        assert lim.watchdog_steps * cfg.step_dt <= 0.05  # a dead rig stops the test in 50 ms
        assert cfg.loop.abort_consecutive <= 25 and cfg.loop.hang_limit <= 22
        assert cfg.loop.duration_s >= 16.0  # the whole crossing
        if backend == "openfresco":
            assert own.transport == "tcp" and not own.check_time
            assert own.channel_map().describe() == (
                "control u_c=disp current=force time=time; "
                "daq x_m=disp v_m=vel force=force current=none time=time"
            )
    # the limits leave the default crossing room: it runs through the virtual rig untripped
    cfg = load_config(DEPLOY / "rig-udp.toml")
    virtual = cfg.model_copy(update={"rig": cfg.rig.model_copy(update={"backend": "virtual"})})
    res = run_chain(virtual, 8000)
    assert res.outcome == "completed", res.events
    lim = cfg.rig.interlock
    assert abs(res.u_c).max() < 0.5 * lim.stroke_max_m
    assert abs(res.f_ss).max() < 0.5 * lim.force_max_n


def test_the_opensees_frame_keeps_the_damper_within_the_rig_s_limits() -> None:
    """deploy/opensees-frame.toml: the whole record, through the virtual rig, keeps the stroke
    and the force well inside the interlocks, and the channels say what the frame's are."""
    pytest.importorskip(
        "openseespy.opensees", reason="openseespy (the test extra) is not installed"
    )
    import importlib.util

    from daemon.loop.chain import run_chain
    from daemon.loop.opensees import OpenSeesBackend

    spec = importlib.util.spec_from_file_location("frame", DEPLOY / "opensees_frame.py")
    assert spec is not None and spec.loader is not None
    frame = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(frame)
    assert frame.modal_frequencies_hz() == pytest.approx([5.44, 15.81, 23.63], abs=0.01)

    cfg = load_config(DEPLOY / "opensees-frame.toml")
    cfg = cfg.model_copy(
        update={
            "numerical": cfg.numerical.model_copy(
                update={
                    "opensees": cfg.numerical.opensees.model_copy(
                        update={"model_file": DEPLOY / "opensees_frame.py"}
                    )
                }
            )
        }
    )
    be = OpenSeesBackend(cfg)
    assert be.n_steps == round(cfg.loop.duration_s / cfg.step_dt) == 4000
    assert be.describe()["channels"]["u_ss"].startswith("first-storey drift")
    res = run_chain(cfg, be.n_steps, numerical=be)
    be.close()
    lim = cfg.rig.interlock
    assert res.outcome == "completed"
    assert 0.5e-3 < np.max(np.abs(res.x_m)) < 0.2 * lim.stroke_max_m
    assert 1e3 < np.max(np.abs(res.f_ss)) < 0.5 * cfg.rig.load_cell.full_scale_n
    assert np.max(np.abs(res.current)) > 1.0  # the law uses the damper's range


def test_the_opensees_frame_lstm_config_is_the_frame_s_with_the_surrogate_of_its_dataset() -> None:
    """deploy/opensees-frame-lstm.toml is deploy/opensees-frame.toml with the LSTM backend and
    the shipped surrogate, which was trained on that configuration's dataset at the loop's dt."""
    from daemon.loop.steps import trained_on_opensees
    from daemon.store.model import load_model

    base = load_config(DEPLOY / "opensees-frame.toml")
    lstm = load_config(DEPLOY / "opensees-frame-lstm.toml")
    assert (base.numerical.backend, lstm.numerical.backend) == ("opensees", "lstm")
    same = {"numerical": {"backend", "model"}}
    assert lstm.model_dump(mode="json", exclude=same) == base.model_dump(mode="json", exclude=same)

    # a path relative to the folder rths is started in: the repository root
    assert lstm.numerical.model == Path("deploy/models/opensees-frame")
    art = load_model(DEPLOY.parent / resolve_model_path(lstm.numerical.model, lstm.step_dt))
    assert art.dt == lstm.step_dt
    assert trained_on_opensees(art.meta)
    built, now = art.meta["dataset"]["config"], base.model_dump(mode="json")
    assert built["numerical"]["opensees"] == now["numerical"]["opensees"]
    assert built["dataset"]["damper_grades"] == now["dataset"]["damper_grades"]
    trained = art.meta["training"]["params"]
    assert list(trained["linear_frequencies_hz"]) == list(base.lstm.linear_frequencies_hz)
    assert trained["linear_damping"] == base.lstm.linear_damping
    assert (trained["rail_delays"], trained["step_input"]) == ([], False)


def test_the_frame_s_surrogate_in_the_loop_follows_the_opensees_model(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The shipped surrogate in the closed loop (ATS, virtual rig, damper) gives the stroke and
    the damper force the OpenSees frame gives in the same loop, over the whole record."""
    pytest.importorskip(
        "openseespy.opensees", reason="openseespy (the test extra) is not installed"
    )
    from daemon.loop.chain import run_chain
    from daemon.loop.steps import numerical_backend

    monkeypatch.chdir(DEPLOY.parent)  # the configs' paths are the repository root's
    runs = {}
    for name in ("opensees-frame.toml", "opensees-frame-lstm.toml"):
        cfg = load_config(DEPLOY / name)
        be = numerical_backend(cfg)
        assert be.n_steps == 4000
        try:
            runs[name] = run_chain(cfg, be.n_steps, numerical=be)
        finally:
            if hasattr(be, "close"):
                be.close()
    ose, sur = runs["opensees-frame.toml"], runs["opensees-frame-lstm.toml"]
    assert ose.outcome == sur.outcome == "completed"
    np.testing.assert_array_equal(sur.r, ose.r)  # the surrogate's input is the model's record
    for sig in ("x_m", "f_ss", "u_ss", "a_body"):
        a, b = getattr(ose, sig), getattr(sur, sig)
        assert np.corrcoef(a, b)[0, 1] > 0.999, sig
        assert np.max(np.abs(b)) == pytest.approx(np.max(np.abs(a)), rel=0.02), sig
