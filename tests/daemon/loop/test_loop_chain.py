"""The loop's numerics in one process: its reference is the monolithic model, its accuracy."""

import numpy as np
import pytest

from daemon.config.root import RthsConfig, config_from_mapping
from daemon.loop.chain import accuracy, run_chain
from daemon.loop.steps import ControllerStep, PhysicsBackend
from substructures.controller.actuator import Actuator
from substructures.controller.amb import Amb
from substructures.controller.ats import Ats, simulate_tracking
from substructures.rig.damper_laws import DamperBank
from substructures.rig.simulated import SimulatedRig
from substructures.train_bridge import simulate

CFG = RthsConfig()
N = 2000  # 4 s of the crossing at 500 Hz


@pytest.fixture(scope="module")
def backend() -> PhysicsBackend:
    return PhysicsBackend(CFG)  # the suspension bridge's eigen-analysis, once


def test_reference_is_the_physics_model_with_the_damper_inside(backend: PhysicsBackend) -> None:
    """The chain's reference equals the dataset path: simulate() with a DamperBank."""
    ref = run_chain(CFG, 600, reference=True, numerical=backend)
    bank = DamperBank([CFG.rig.law], CFG.damper, CFG.step_dt)
    mono = simulate(backend.model, bank.force, n_steps=600, record_contact=False)
    np.testing.assert_array_equal(ref.outputs, mono.outputs[0])
    np.testing.assert_array_equal(ref.f_applied, mono.inputs[0, :, 0])
    np.testing.assert_array_equal(ref.r, mono.inputs[0, :, 1])
    np.testing.assert_array_equal(ref.x_m, ref.u_ss)  # no actuator in the reference


def test_hybrid_run_is_within_3_percent_and_ats_removes_the_lag(backend: PhysicsBackend) -> None:
    ref = run_chain(CFG, N, reference=True, numerical=backend)
    hyb = run_chain(CFG, N, numerical=backend)
    acc = accuracy(hyb, ref, CFG.step_dt)
    for name in ("a_body", "u_ss", "v_body"):
        assert abs(acc["peak_value_error"][name]) <= 0.03, (name, acc)
    assert abs(acc["tracking"]["delay_s"]) <= 1e-3
    assert acc["tracking"]["nrmse"] <= 0.01
    # without compensation the plant lags by about 20-25 ms and tracks far worse
    off = config_from_mapping({"controller": {"ats": {"enabled": False}}})
    unc = accuracy(run_chain(off, N, numerical=backend), ref, CFG.step_dt)
    assert 0.015 <= unc["tracking"]["delay_s"] <= 0.03
    assert unc["tracking"]["nrmse"] > 3 * acc["tracking"]["nrmse"]
    assert unc["peak_error"]["a_body"] > acc["peak_error"]["a_body"]


def test_accuracy_reports_every_j_and_an_on_off_laws_switch_timing(
    backend: PhysicsBackend,
) -> None:
    """Against itself the reference scores zero everywhere; a hybrid on-off run is judged by
    its switches, which the ATS-compensated loop times within a few steps of the reference's."""
    onoff = config_from_mapping(
        {"rig": {"law": {"kind": "skyhook", "skyhook": {"mode": "on_off"}}}}
    )
    ref = run_chain(onoff, 1000, reference=True, numerical=backend)
    same = accuracy(ref, ref, CFG.step_dt, switching=True)
    assert set(same["benchmark"]) == {f"J{i}" for i in range(1, 10)}
    assert all(v == 0.0 for v in same["benchmark"].values())
    assert all(v == 0.0 for v in same["rms_value_error"].values())
    sw = same["switching"]
    assert sw["n_reference"] == sw["n_hybrid"] > 0
    assert sw["matched"] == 1.0 and sw["mean_abs"] == 0.0
    hyb = accuracy(run_chain(onoff, 1000, numerical=backend), ref, CFG.step_dt, switching=True)
    assert hyb["benchmark"]["J2"] > 0 and hyb["benchmark"]["J8"] > 0
    assert hyb["switching"]["n_reference"] == sw["n_reference"]
    assert hyb["switching"]["matched"] > 0.5
    assert "switching" not in accuracy(ref, ref, CFG.step_dt)


def test_a_hybrid_that_stopped_early_says_where_and_why(backend: PhysicsBackend) -> None:
    """Its J are over the steps it ran, and the accuracy says so: a bench over conditions
    would otherwise report a run cut short as if it were the whole one."""
    ref = run_chain(CFG, 600, reference=True, numerical=backend)
    done = accuracy(run_chain(CFG, 600, numerical=backend), ref, CFG.step_dt)
    assert (done["outcome"], done["stopped_at_step"], done["stop"]) == ("completed", None, None)
    short = config_from_mapping({"rig": {"interlock": {"stroke_max_m": 0.001}}})  # ±1 mm
    cut = accuracy(run_chain(short, 600, numerical=backend), ref, CFG.step_dt)
    assert cut["outcome"] == "tripped" and 0 < cut["stopped_at_step"] < 599
    assert cut["steps"] == cut["stopped_at_step"] + 1
    assert cut["stop"].startswith("INTERLOCK_STROKE: ") and "±1 mm" in cut["stop"]


def test_hybrid_run_on_the_bundled_lstm_is_within_3_percent(backend: PhysicsBackend) -> None:
    """The closed-loop accuracy with the default backend, against the same physics
    reference (the whole crossing is bench/accuracy.py --backend lstm)."""
    from daemon.loop.steps import LstmBackend

    ref = run_chain(CFG, N, reference=True, numerical=backend)
    hyb = run_chain(CFG, N, numerical=LstmBackend(CFG))
    acc = accuracy(hyb, ref, CFG.step_dt)
    for name in ("a_body", "u_ss", "v_body"):
        assert abs(acc["peak_value_error"][name]) <= 0.03, (name, acc)
    assert abs(acc["tracking"]["delay_s"]) <= 1e-3
    assert acc["tracking"]["nrmse"] <= 0.01


def test_replaying_the_applied_forces_reproduces_a_run(backend: PhysicsBackend) -> None:
    """Forces handed to the numerical step fix the whole run, held forces included."""
    run = run_chain(CFG, 400, numerical=backend)
    held = run.f_applied.copy()
    held[100:110] = held[99]  # as the supervisor does after ten misses
    a = run_chain(CFG, 400, numerical=backend, f_applied=held)
    b = run_chain(CFG, 400, numerical=backend, f_applied=held)
    np.testing.assert_array_equal(a.outputs, b.outputs)
    np.testing.assert_array_equal(a.outputs[:100], run.outputs[:100])
    assert not np.array_equal(a.outputs[100:], run.outputs[100:])


def test_controller_step_is_the_ats_loop_and_its_velocity_is_the_pistons() -> None:
    cfg = CFG
    dt = cfg.step_dt
    t = np.arange(1500) * dt
    x_t = 2e-3 * np.sin(2 * np.pi * 1.0 * t) + 0.5e-3 * np.sin(2 * np.pi * 3.3 * t)
    v_t = np.gradient(x_t, dt)
    ctl = ControllerStep(cfg)
    plant = SimulatedRig(cfg.controller.actuator, cfg.damper, dt)
    rows = []
    for x, v in zip(x_t, v_t, strict=True):  # command, the rig's plant, observe
        c = ctl.step(x, v, 0.0)
        x_m, v_m = plant.move(c.u_c)
        ctl.observe(x_m)
        rows.append((c.x_t, c.v_t, c.u_c, x_m, v_m, *ctl.coefficients[:3]))
    vals = np.array(rows)
    ref = simulate_tracking(
        x_t, Actuator(cfg.controller.actuator, dt), Ats(cfg.controller.ats, dt), velocity=v_t
    )
    np.testing.assert_array_equal(vals[:, 2], ref.command)
    np.testing.assert_array_equal(vals[:, 3], ref.measured)
    np.testing.assert_array_equal(vals[:, 5:8], ref.coefficients)
    # v_m is the piston's velocity at t_k: check against the same plant stepped 20 times finer
    # with the same held commands, differentiated centrally over ±dt/20
    m = 20
    fine = Actuator(cfg.controller.actuator, dt / m)
    x_f = np.array([fine.step(u) for u in np.repeat(vals[:, 2], m)])
    h = dt / m
    ks = np.arange(1, len(vals) - 1)
    v_ref = (x_f[ks * m + 1] - x_f[ks * m - 1]) / (2 * h)
    v_m = vals[ks, 4]
    assert np.max(np.abs(v_m - v_ref)) < 1e-3 * np.max(np.abs(v_m))


def test_controller_step_runs_the_amb_as_simulate_tracking_does() -> None:
    cfg = config_from_mapping({**CFG.model_dump(mode="json"), "controller": {"compensator": "amb"}})
    dt = cfg.step_dt
    t = np.arange(1500) * dt
    x_t = 2e-3 * np.sin(2 * np.pi * 1.0 * t) + 0.5e-3 * np.sin(2 * np.pi * 6.0 * t)
    v_t = np.gradient(x_t, dt)
    ctl = ControllerStep(cfg)
    assert isinstance(ctl.compensator, Amb)
    plant = Actuator(cfg.controller.actuator, dt)
    rows = []
    for x, v in zip(x_t, v_t, strict=True):
        c = ctl.step(x, v, 0.0)
        x_m = plant.step(c.u_c)
        ctl.observe(x_m)
        rows.append((c.u_c, x_m, c.a0, c.a1, c.a2, *ctl.coefficients))
    vals = np.array(rows)
    ref = simulate_tracking(
        x_t, Actuator(cfg.controller.actuator, dt), Amb(cfg.controller.amb, dt), velocity=v_t
    )
    np.testing.assert_array_equal(vals[:, 0], ref.command)
    np.testing.assert_array_equal(vals[:, 1], ref.measured)
    np.testing.assert_array_equal(vals[:, 5:9], ref.coefficients)
    # the published a0 … a2 are the gains that shaped each command: θ0 … θ2 before observing
    np.testing.assert_array_equal(vals[1:, 2:5], ref.coefficients[:-1, :3])
    assert ref.coefficients[-1, 3] > 0.0  # and the fourth, on x⃛_t, is identified


def test_lstm_backend_sees_the_rail_the_physics_model_sees(
    tmp_path, backend: PhysicsBackend
) -> None:
    """r(k) of the LSTM backend is the profile under the physics model's front wheelset."""
    from daemon.loop.steps import LstmBackend
    from daemon.store.model import save_model
    from substructures.lstm.architecture import LstmArchitecture
    from substructures.lstm.normalisation import Normalisation

    arch = LstmArchitecture(hidden_size=4, num_layers=1)
    rng = np.random.default_rng(0)
    arrays = {k: rng.standard_normal(s).astype(np.float32) for k, s in arch.tensor_shapes().items()}
    norm = Normalisation(np.zeros(2), np.ones(2), np.zeros(4), np.ones(4))
    save_model(tmp_path / "m", arch, arrays, norm, dt=0.002, dataset={"content_hash": "sha256:x"})
    cfg = config_from_mapping({"numerical": {"backend": "lstm", "model": str(tmp_path / "m")}})
    lstm = LstmBackend(cfg)
    assert lstm.n_steps == backend.n_steps
    ks = range(0, backend.n_steps, 97)
    np.testing.assert_array_equal(
        [lstm.irregularity(k) for k in ks], [backend.irregularity(k) for k in ks]
    )
