"""bench/coupling.py: each path of the coupling error alone in the offline twin. The physics
loop whose damper sees the exact stroke and velocity is its reference (every response error 0)
while the compensator still adapts on the piston it drives, and the force-correction lever adds
the damper's nominal tangent times the tracking error to what the load cell read."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from daemon.config.root import RthsConfig
from daemon.lifecycle import ReturnType
from daemon.rig.interface import RigCommand
from daemon.rig.virtual import VirtualRig
from tests.support.bench_scripts import load_script

coupling = load_script("coupling")


def test_the_physics_loop_with_both_paths_exact_is_its_reference(
    capsys: pytest.CaptureFixture[str],
) -> None:
    argv = ["--backends", "physics", "--temperatures", "-27", "--steps", "400"]
    argv += ["--compensator", "amb"]
    variants = "hybrid,exact_both,force_correction"
    assert coupling.main([*argv, "--variants", variants, "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)["conditions"]
    assert row["compensator"] == "amb"
    got = row["variants"]
    assert list(got) == variants.split(",")
    exact = got["exact_both"]
    responses = ("j3_a_body_pct", "j3_u_ss_pct", "rms_u_ss_pct", "rms_f_ss_pct", "J6_pct")
    assert all(abs(exact[k]) < 1e-9 for k in responses), exact
    # the rig still reports the piston it drives: its tracking error is there, as in the hybrid
    assert (
        exact["J2_pct"] == pytest.approx(got["hybrid"]["J2_pct"], rel=0.5) and exact["J2_pct"] > 0
    )
    assert got["hybrid"]["j3_a_body_pct"] > 0.01  # the loop itself is not its reference
    assert got["force_correction"] != got["hybrid"]  # the lever changes the loop
    w = row["where"]  # where the hybrid's error lies, by band and about the reversals
    assert w["bands_hz"] == [*coupling.BANDS_HZ, 250.0]
    for name, unit in (("f_ss", "n"), ("a_body", "m_s2")):
        err, ref = w[name][f"error_rms_{unit}"], w[name][f"reference_rms_{unit}"]
        assert len(err) == len(ref) == len(coupling.BANDS_HZ) and sum(ref) > 0 and sum(err) > 0
        rev = w[name]["at_reversals"]
        assert rev["reversals"] > 0 and all(0.0 <= rev[k] <= 1.0 for k in ("time", "energy"))


def test_the_force_correction_adds_the_nominal_tangent_times_the_tracking_error() -> None:
    cfg = RthsConfig()
    plain, corrected = VirtualRig(cfg), coupling._CorrectedRig(cfg)
    for rig in (plain, corrected):
        assert rig.configure() is ReturnType.OK and rig.activate() is ReturnType.OK
    p, dt = cfg.damper, cfg.step_dt
    errors = []
    for k in range(300):
        w_t = 2 * np.pi * 2.0 * k * dt  # 4 mm at 2 Hz
        x_t, v_t = 4e-3 * np.sin(w_t), 4e-3 * 2 * np.pi * 2.0 * np.cos(w_t)
        cmd = RigCommand(step=k, u_c=x_t, x_t=x_t, v_t=v_t, v_body=0.05, v_bogie=0.01)
        assert plain.exchange(cmd) is ReturnType.OK and corrected.exchange(cmd) is ReturnType.OK
        a, b = plain.state, corrected.state
        assert (a.x_m, a.v_m, a.current) == (b.x_m, b.v_m, b.current)  # the same rig under it
        tangent = (p.c0a + p.c0b * a.current) * (v_t - a.v_m) + p.k0 * (x_t - a.x_m)
        assert b.force == pytest.approx(a.force + tangent, rel=1e-12, abs=1e-9)
        errors.append(abs(v_t - a.v_m))
    assert max(errors) > 1e-3  # the uncompensated plant lags: there was an error to correct


def test_the_reference_is_judged_against_itself_on_its_own_instants() -> None:
    rng = np.random.default_rng(3)
    coarse = SimpleNamespace(**{k: rng.standard_normal(50) for k in ("a_body", "u_ss", "v_body")})
    coarse.f_ss = rng.standard_normal(50)
    fine = SimpleNamespace()
    for k, v in vars(coarse).items():  # the coarse run's values at even samples, others between
        x = rng.standard_normal(100)
        x[::2] = v
        setattr(fine, k, x)
    got = coupling._against(coarse, fine, 2)
    assert set(got) == {"j3_a_body_pct", "j3_u_ss_pct", "j3_v_body_pct", "rms_u_ss_pct",
                        "rms_f_ss_pct"}  # fmt: skip
    assert all(v == 0.0 for v in got.values()), got  # t_k = k·dt: sample 2k of the finer run
    fine.a_body[::2] *= 1.1
    assert coupling._against(coarse, fine, 2)["j3_a_body_pct"] == pytest.approx(100 / 11)


def test_convergence_runs_the_reference_at_two_and_four_times_the_rate(
    capsys: pytest.CaptureFixture[str],
) -> None:
    argv = ["--convergence", "--temperatures", "0", "--steps", "300", "--json"]
    assert coupling.main(argv) == 0
    (row,) = json.loads(capsys.readouterr().out)["convergence"]
    assert (row["backend"], row["temperature_degc"], row["rate_hz"]) == ("reference", 0.0, 500.0)
    for key in ("against_2x", "against_4x", "2x_against_4x"):
        assert 0.0 < row[key]["j3_u_ss_pct"] < 20.0, row  # close, and not the same run
