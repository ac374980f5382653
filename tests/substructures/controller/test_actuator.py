"""Actuator plant: the vRTHS benchmark figures (domain.md §2), ZOH exactness, noise, stroke."""

import numpy as np
import pytest
import scipy.integrate
from pydantic import ValidationError

from substructures.controller.actuator import Actuator, plant
from substructures.params import ActuatorParams

DT = 0.002


def test_benchmark_dc_gain_and_poles() -> None:
    g = plant()
    assert g.order == 5
    # domain.md quotes 0.982 (3 s.f.): a1b0 / (a1b0 + b2·a3·k_e) = 0.98190
    assert g.dc_gain() == pytest.approx(0.982, abs=5e-4)
    f, zeta = g.natural_frequencies()
    # quoted to 3 s.f.: tolerances are half a unit of the last quoted digit
    assert f == pytest.approx([7.68, 46.9, 67.2], abs=0.05)
    assert f[0] == pytest.approx(7.68, abs=0.005)
    assert zeta[0] == pytest.approx(1.0, abs=1e-9)  # the real pole
    assert zeta[1] == pytest.approx(0.62, abs=0.005)
    assert zeta[2] == pytest.approx(0.019, abs=0.0005)
    assert g.is_stable()


@pytest.mark.parametrize(
    ("f_hz", "delay_ms", "tol_ms"),
    # "≈ 25 ms below 1 Hz" and "19 ms" are quoted to 2 s.f. (±0.5 ms), "22.7 ms" to 3 (±0.05 ms)
    [(0.1, 25.0, 0.5), (0.5, 25.0, 0.5), (1.0, 25.0, 0.5), (5.0, 22.7, 0.05), (10.0, 19.0, 0.5)],
)
def test_benchmark_equivalent_delay(f_hz: float, delay_ms: float, tol_ms: float) -> None:
    assert plant().equivalent_delay(f_hz) * 1e3 == pytest.approx(delay_ms, abs=tol_ms)


def test_discretised_plant_adds_half_a_sample() -> None:
    act = Actuator(dt=DT)
    for f in (0.5, 1.0, 3.3):
        extra = act.discrete.equivalent_delay(f) - act.continuous.equivalent_delay(f)
        assert extra == pytest.approx(DT / 2, abs=2e-6)  # ZOH hold lag, ω·dt ≪ 1
    assert act.discrete.dc_gain() == pytest.approx(act.continuous.dc_gain(), rel=1e-10)


def test_third_order_reduction_tracks_the_full_plant() -> None:
    g3 = plant(ActuatorParams(model="third_order"))
    assert g3.order == 3
    assert g3.dc_gain() == pytest.approx(2.53e6 / 2.576e6, rel=1e-12)
    full = plant()
    for f in (0.5, 1.0, 5.0, 10.0):  # the reduction keeps the delay within 0.1 ms to 10 Hz
        assert g3.equivalent_delay(f) == pytest.approx(full.equivalent_delay(f), abs=1e-4)


def test_zoh_is_exact_at_step_instants() -> None:
    """Against a fine-step integration of the continuous ODE with piecewise-constant input."""
    act = Actuator(dt=DT)
    g = act.continuous
    rng = np.random.default_rng(3)
    u = np.repeat(rng.uniform(-0.01, 0.01, 25), 4)  # 100 steps, held 4 steps at a time
    x = np.zeros(g.order)
    y_ref = np.empty(u.size)
    for k, uk in enumerate(u):
        y_ref[k] = g.C @ x  # D = 0
        sol = scipy.integrate.solve_ivp(
            lambda _t, s, uk=uk: g.A @ s + g.B * uk,
            (0.0, DT),
            x,
            method="DOP853",
            rtol=1e-12,
            atol=1e-16,
            max_step=DT / 20,
        )
        x = sol.y[:, -1]
    y = np.array([act.step(float(uk)) for uk in u])
    np.testing.assert_allclose(y, y_ref, rtol=0, atol=1e-10 * np.max(np.abs(y_ref)))
    assert np.max(np.abs(y_ref)) > 1e-3  # the comparison saw a real response


def test_step_response_settles_at_dc_gain() -> None:
    act = Actuator(dt=DT)
    y = [act.step(0.01) for _ in range(1000)]
    assert y[0] == 0.0  # strictly proper: x_m[0] depends on commands before step 0
    assert y[-1] == pytest.approx(0.01 * act.continuous.dc_gain(), rel=1e-7)  # 67 Hz mode: e^-16
    act.reset()
    assert act.step(0.01) == 0.0 and act.position == 0.0


def test_sensor_noise_rms_and_reproducibility() -> None:
    p = ActuatorParams(sensor_noise_rms=1.6e-5, noise_seed=11)
    act = Actuator(p, DT)
    n = 20_000
    e = np.empty(n)
    for k in range(n):
        e[k] = act.step(0.0) - act.position
    # the rms estimate has a relative standard deviation of 1/sqrt(2n) = 0.5 %
    assert np.sqrt(np.mean(e**2)) == pytest.approx(1.6e-5, rel=0.03)
    act.reset()
    again = np.array([act.step(0.0) for _ in range(100)])
    np.testing.assert_array_equal(again, e[:100])


def test_stroke_saturates_command_and_position() -> None:
    act = Actuator(ActuatorParams(stroke=0.005), DT)
    y = np.array([act.step(0.05 * np.sin(2 * np.pi * k * DT)) for k in range(2000)])
    assert np.max(np.abs(y)) <= 0.005
    assert np.max(y) > 0.0045  # it does reach the limit region


def test_non_finite_command_is_rejected() -> None:
    act = Actuator(dt=DT)
    act.step(0.001)
    with pytest.raises(ValueError, match="finite"):
        act.step(float("nan"))
    with pytest.raises(ValueError, match="finite"):
        act.step(float("inf"))
    assert np.isfinite(act.step(0.0))


def test_unstable_or_improper_plant_is_rejected_at_validation() -> None:
    with pytest.raises(ValidationError, match="actuator plant is unstable"):
        ActuatorParams(model="transfer_function", num=[1.0], den=[1.0, -0.5])
    with pytest.raises(ValidationError, match="unstable"):
        ActuatorParams(a1b0=1e16)  # too much loop gain: the benchmark's servo loop goes unstable
    with pytest.raises(ValidationError, match="improper"):
        ActuatorParams(model="transfer_function", num=[1.0, 0.0, 0.0], den=[1.0, 1.0])
    with pytest.raises(ValidationError, match="extra"):
        ActuatorParams.model_validate({"a1b0": 2e13, "typo": 1})
    # bypassing validation still cannot build an unstable plant
    bad = ActuatorParams.model_construct(model="transfer_function", num=[1.0], den=[1.0, -1.0])
    with pytest.raises(ValueError, match="unstable"):
        plant(bad)


def test_custom_transfer_function() -> None:
    p = ActuatorParams(model="transfer_function", num=[0.9], den=[0.02, 1.0])
    act = Actuator(p, DT)
    assert act.continuous.dc_gain() == pytest.approx(0.9)
    assert act.continuous.equivalent_delay(0.01) == pytest.approx(0.02, rel=1e-3)


def test_a_config_with_an_unstable_plant_fails_to_load() -> None:
    from daemon.config.root import config_from_mapping
    from daemon.errors import ConfigError

    bad = {"controller": {"actuator": {"model": "transfer_function", "den": [1.0, -1.0]}}}
    with pytest.raises(ConfigError, match=r"controller\.actuator.*unstable"):
        config_from_mapping(bad, "bench.toml")
