"""ATS compensator on the vRTHS plant: domain.md §1's figures, limits, trigger, bad data."""

import math

import numpy as np
import pytest
import scipy.signal
from pydantic import ValidationError

from substructures.controller.actuator import Actuator
from substructures.controller.ats import Ats, butterworth_lowpass, simulate_tracking
from substructures.controller.lti import simulate
from substructures.controller.metrics import cross_correlation_delay, nrmse
from substructures.params import ActuatorParams, AtsParams

DT = 0.002
T = np.arange(15_000) * DT  # 30 s at 500 Hz
W1, W2 = 2 * np.pi * 1.0, 2 * np.pi * 3.3
A1, A2 = 0.010, 0.002  # m: a 10 mm 1 Hz stroke with a 2 mm 3.3 Hz ripple
X_T = A1 * np.sin(W1 * T) + A2 * np.sin(W2 * T)
V_T = A1 * W1 * np.cos(W1 * T) + A2 * W2 * np.cos(W2 * T)
ACC_T = -A1 * W1**2 * np.sin(W1 * T) - A2 * W2**2 * np.sin(W2 * T)
SETTLED = T >= 10.0


@pytest.fixture(scope="module")
def runs() -> dict:
    act = Actuator(dt=DT)
    return {
        "off": simulate_tracking(X_T, act),
        "given": simulate_tracking(X_T, act, Ats(dt=DT), velocity=V_T, acceleration=ACC_T),
        "differenced": simulate_tracking(X_T, act, Ats(dt=DT)),
    }


def test_uncompensated_plant_lags_25_ms(runs: dict) -> None:
    r = runs["off"]
    lag = cross_correlation_delay(r.target[SETTLED], r.measured[SETTLED], DT)
    # Gp's phase delay is 24.9 ms at 1 Hz and 23.9 ms at 3.3 Hz, plus the ZOH's 1 ms
    assert lag == pytest.approx(0.0257, abs=0.0005)
    # domain.md §1: NRMSE 5.5 % uncompensated (RMS error / range of the target)
    assert nrmse(r.target[SETTLED], r.measured[SETTLED]) == pytest.approx(0.055, abs=0.003)


@pytest.mark.parametrize("mode", ["given", "differenced"])
def test_converges_to_the_reference_coefficients(runs: dict, mode: str) -> None:
    c = runs[mode].coefficients[SETTLED].mean(axis=0)
    # domain.md §1's re-implementation fits (1.018, 0.0263 s, 1.6e-4 s²) on rows whose ẋ_m and
    # ẍ_m lag x_m by half and one sample (backward differences); the rows centred on one
    # sample move a1 and a2 to (0.0265 s, 1.35e-4 s²), and the tracking error to a quarter
    assert c[0] == pytest.approx(1.018, abs=0.002)
    assert c[1] == pytest.approx(0.0265, abs=0.0003)
    assert c[2] == pytest.approx(1.35e-4, abs=0.1e-4)
    # A = 1/a0 close to the plant's gain over the band, τ = a1/a0 close to its delay
    ats = Ats(AtsParams(initial_a0=c[0], expected_delay=c[1], initial_a2=c[2]), DT)
    assert ats.coefficients == tuple(c)
    assert ats.amplitude == pytest.approx(1 / c[0])
    assert 0.024 < ats.delay < 0.0265


@pytest.mark.parametrize("mode", ["given", "differenced"])
def test_tracking_error_and_residual_delay(runs: dict, mode: str) -> None:
    r = runs[mode]
    x_t, x_m = r.target[SETTLED], r.measured[SETTLED]
    # domain.md §1: 0.41 %; the target is ≤ 1 % and ≤ 1 ms residual lag (25 ms uncompensated)
    assert nrmse(x_t, x_m) < 0.0041
    assert abs(cross_correlation_delay(x_t, x_m, DT)) < 1e-3


def test_rate_limits_and_bounds_are_honoured(runs: dict) -> None:
    p = AtsParams()
    assert Ats(p, DT).max_step == (0.2, 0.005, 1e-4)  # domain.md §1's MRC at 500 Hz, exactly
    for r in runs["given"], runs["differenced"]:
        steps = np.abs(np.diff(r.coefficients, axis=0))
        assert np.all(steps <= np.array(p.max_rate_per_s) * DT * (1 + 1e-12))
        for i, (lo, hi) in enumerate((p.a0_bounds, p.a1_bounds, p.a2_bounds)):
            assert lo <= r.coefficients[:, i].min() and r.coefficients[:, i].max() <= hi


def test_slow_rate_limit_ramps_at_exactly_the_limit() -> None:
    # per second; per 2 ms sample (1e-4, 1e-6, 1e-8)
    p = AtsParams(max_rate_per_s=(0.05, 5e-4, 5e-6), expected_delay=0.0, initial_a2=0.0)
    r = simulate_tracking(X_T[:2000], Actuator(dt=DT), Ats(p, DT), velocity=V_T[:2000])
    d = np.diff(r.coefficients[:, 1])
    started = np.flatnonzero(d)[0]
    np.testing.assert_allclose(d[started : started + 500], 1e-6, rtol=1e-9)


def test_box_bounds_hold_against_a_plant_that_wants_more() -> None:
    # gain 0.5 wants a0 = 2, beyond the upper bound 1.3
    act = Actuator(ActuatorParams(model="transfer_function", num=[0.5], den=[0.01, 1.0]), DT)
    r = simulate_tracking(X_T[:5000], act, Ats(dt=DT), velocity=V_T[:5000])
    assert r.coefficients[:, 0].max() == 1.3
    assert r.coefficients[-1000:, 0].min() == 1.3


def test_adaptation_waits_for_the_threshold_then_latches() -> None:
    ats = Ats(dt=DT)
    act = Actuator(dt=DT)
    small = 0.09e-3 * np.sin(W1 * T[:2000])  # 0.09 mm peak: below 0.1 mm
    for x in small:
        u = ats.command(float(x))
        assert u == float(x)  # no lead before adaptation is on
        ats.observe(act.step(u))
    assert not ats.active and ats.n_fits == 0
    assert ats.coefficients == AtsParams().initial
    for x in 10 * small[:500]:
        ats.observe(act.step(ats.command(float(x))))
    assert ats.active and ats.n_fits > 0
    n = ats.n_fits
    for x in small[:500]:  # latched: keeps adapting on small motion
        ats.observe(act.step(ats.command(float(x))))
    assert ats.active and ats.n_fits > n


def _converged() -> tuple[Ats, Actuator]:
    ats, act = Ats(dt=DT), Actuator(dt=DT)
    for k in range(3000):
        ats.observe(act.step(ats.command(float(X_T[k]), float(V_T[k]))))
    return ats, act


def test_nan_measurement_keeps_the_coefficients() -> None:
    ats, act = _converged()
    before = ats.coefficients
    ats.command(float(X_T[3000]), float(V_T[3000]))
    act.step(0.0)
    assert ats.observe(float("nan")) is False
    assert ats.coefficients == before and ats.n_invalid == 1
    assert ats.observe(float("inf")) is False
    assert ats.coefficients == before and ats.n_invalid == 2
    for k in range(3001, 3200):  # and it carries on, finite and converged
        ats.observe(act.step(ats.command(float(X_T[k]), float(V_T[k]))))
    assert all(math.isfinite(a) for a in ats.coefficients)
    after = ats.coefficients
    assert after[:2] == pytest.approx(before[:2], rel=0.01)
    assert after[2] == pytest.approx(before[2], rel=0.1)  # one held sample stays in the window


def test_singular_window_keeps_the_coefficients() -> None:
    ats, _ = _converged()
    act_free = Actuator(dt=DT)  # a plant at rest: x_m = 0 exactly
    for _ in range(1000):  # 2 s of nothing: the 1 s window empties; the filters ring out
        ats.observe(act_free.step(ats.command(0.0, 0.0, 0.0)))
    held = ats.coefficients
    n_singular = ats.n_singular
    for _ in range(100):
        ats.observe(0.0)
        ats.command(0.0, 0.0, 0.0)
    assert ats.n_singular > n_singular
    assert ats.coefficients == held
    assert all(math.isfinite(a) for a in held)


def test_disabled_and_fixed_modes() -> None:
    off = Ats(AtsParams(enabled=False), DT)
    assert off.command(0.003, 0.1, 1.0) == 0.003
    fixed = AtsParams(adaptive=False, initial_a2=2e-4)
    r = simulate_tracking(X_T[:3000], Actuator(dt=DT), Ats(fixed, DT), velocity=V_T[:3000])
    np.testing.assert_array_equal(r.coefficients, np.tile(fixed.initial, (3000, 1)))
    a0, a1, a2 = fixed.initial
    v = V_T[:3000]
    acc = (1.5 * v[2:] - 2.0 * v[1:-1] + 0.5 * v[:-2]) / DT  # second-order backward difference
    np.testing.assert_allclose(r.command[2:], a0 * X_T[2:3000] + a1 * v[2:] + a2 * acc)
    assert r.command[1] == pytest.approx(a0 * X_T[1] + a1 * v[1] + a2 * (v[1] - v[0]) / DT)


def test_the_lead_is_faded_in_once_adaptation_is_on() -> None:
    p = AtsParams(max_rate_per_s=(0.0, 0.0, 0.0))  # the coefficients stay at the prior
    ats = Ats(p, DT)
    n_fade = round(p.lead_fade_s / DT)
    assert ats.command(0.0, 0.0, 0.0) == 0.0
    ats.observe(0.2e-3)  # beyond the threshold: adaptation on
    assert ats.active
    a0, a1, _ = p.initial
    got = [ats.command(1e-3, 0.01, 0.0) for _ in range(n_fade + 5)]
    want = [a0 * 1e-3 + min(1.0, i / n_fade) * a1 * 0.01 for i in range(n_fade + 5)]
    assert got == pytest.approx(want, rel=1e-12)


def test_the_prior_has_no_acceleration_lead() -> None:
    # a2·ẍ_t gains 4·a2/dt² at the Nyquist rate: before a fit it would turn a step-to-step
    # oscillation of the force into a larger one of the command against a plant without lag
    p = AtsParams()
    assert p.initial == (1.0, p.expected_delay, 0.0)


def test_differencing_fallback_formula() -> None:
    p = AtsParams(adaptive=False, initial_a2=1e-4)
    ats = Ats(p, DT)
    a0, a1, a2 = p.initial
    xs = [0.0, 1e-3, 3e-3, 6e-3, 8e-3]
    u = [ats.command(x) for x in xs]
    # second-order backward differences, without the half-sample lag of the first-order one
    vs = [0.0, 1e-3 / DT]
    vs += [(1.5 * xs[i] - 2 * xs[i - 1] + 0.5 * xs[i - 2]) / DT for i in (2, 3, 4)]
    acc = (1.5 * vs[4] - 2 * vs[3] + 0.5 * vs[2]) / DT
    assert u[4] == pytest.approx(a0 * xs[4] + a1 * vs[4] + a2 * acc, rel=1e-12)
    assert u[1] == pytest.approx(a0 * xs[1] + a1 * vs[1] + a2 * vs[1] / DT, rel=1e-12)
    assert u[0] == 0.0


@pytest.mark.parametrize("order", [1, 2, 3, 6, 9])
def test_the_analog_butterworth_is_scipy_signals(order: int) -> None:
    from substructures.controller.ats import _butter_analog

    b, a = _butter_analog(order, 2 * np.pi * 20.0)
    sb, sa = scipy.signal.butter(order, 2 * np.pi * 20.0, analog=True)
    np.testing.assert_allclose(b, sb, rtol=1e-12)
    np.testing.assert_allclose(a, sa, rtol=1e-12)


def test_filter_is_the_authors_zoh_butterworth() -> None:
    """Same as scipy's ZOH discretisation of butter(6, 2π·20, 's') applied by lfilter."""
    f = butterworth_lowpass(6, 20.0, DT)
    b, a = scipy.signal.butter(6, 2 * np.pi * 20.0, analog=True)
    bd, ad, _ = scipy.signal.cont2discrete((b, a), DT, method="zoh")
    u = np.random.default_rng(5).standard_normal(600)
    np.testing.assert_allclose(
        simulate(f, u).outputs, scipy.signal.lfilter(bd[0], ad, u), rtol=0, atol=1e-9
    )
    assert f.dc_gain() == pytest.approx(1.0, rel=1e-9)
    assert abs(f.freq_response([20.0])[0]) == pytest.approx(2**-0.5, rel=0.01)
    with pytest.raises(ValueError, match="cut-off"):
        butterworth_lowpass(6, 300.0, DT)


def test_bad_parameters_are_rejected() -> None:
    with pytest.raises(ValidationError, match="exceeds upper bound"):
        AtsParams(a1_bounds=(0.05, 0.01))
    with pytest.raises(ValidationError, match="outside its bounds"):
        AtsParams(expected_delay=0.1)
    with pytest.raises(ValidationError, match="extra"):
        AtsParams.model_validate({"windw": 1.0})
    with pytest.raises(ValueError, match="at least 3"):
        Ats(AtsParams(window=0.01), DT)
    with pytest.raises(ValueError, match="differs"):
        simulate_tracking(X_T[:10], Actuator(dt=DT), Ats(dt=0.001))


def test_the_same_parameters_identify_the_same_way_at_1_khz() -> None:
    """Thinning and rate limits are in seconds: at 1 kHz SN doubles, MRC per sample halves,
    and the fit converges to the same coefficients on the same plant and target."""
    dt = 0.001
    ats = Ats(dt=dt)
    assert (Ats(dt=DT).thinning, Ats(dt=DT).q) == (4, 125)
    assert (ats.thinning, ats.q) == (8, 125)
    assert ats.max_step == pytest.approx((0.1, 0.0025, 5e-5), rel=1e-15)
    t = np.arange(round(T[-1] / dt) + 1) * dt
    x = A1 * np.sin(W1 * t) + A2 * np.sin(W2 * t)
    v = A1 * W1 * np.cos(W1 * t) + A2 * W2 * np.cos(W2 * t)
    r = simulate_tracking(x, Actuator(dt=dt), ats, velocity=v)
    settled = t >= 10.0
    c = r.coefficients[settled].mean(axis=0)
    # as at 500 Hz (1.018, 26.4 ms), less the half step of zero-order hold that 1 ms saves
    assert c[0] == pytest.approx(1.018, abs=0.002)
    assert c[1] == pytest.approx(0.0264 - 0.0005, abs=0.0002)
    assert nrmse(x[settled], r.measured[settled]) < 0.0041
    assert abs(cross_correlation_delay(x[settled], r.measured[settled], dt)) < 1e-3
    per_second = np.abs(np.diff(r.coefficients, axis=0)).max(axis=0) / dt
    assert np.all(per_second <= np.array(AtsParams().max_rate_per_s) * (1 + 1e-12))


def test_thinning_rounds_to_whole_samples() -> None:
    assert Ats(AtsParams(thinning_s=0.008), 1 / 600).thinning == 5  # 4.8 samples
    assert Ats(AtsParams(thinning_s=0.0001), DT).thinning == 1
    with pytest.raises(ValueError, match="thinned by 200"):
        Ats(AtsParams(thinning_s=0.4), DT)
