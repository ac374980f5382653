"""Tracking metrics against signals with known delay and error."""

import numpy as np
import pytest

from substructures.controller.metrics import (
    BENCHMARK_CRITERIA,
    benchmark_criteria,
    cross_correlation_delay,
    fitted_delay,
    nrmse,
    nstd_error,
    peak_error,
    peak_value_error,
    reversal_share,
    rms_by_band,
    rms_value_error,
    switch_times,
    switching_timing,
    tracking_metrics,
)

DT = 0.002
T = np.arange(5000) * DT


def _signal(t: np.ndarray) -> np.ndarray:
    return 0.01 * np.sin(2 * np.pi * 1.0 * t) + 0.004 * np.sin(2 * np.pi * 3.3 * t + 0.4)


@pytest.mark.parametrize("delay", [0.0, 0.0066, 0.0251, -0.0043])
def test_delay_is_recovered_to_a_fraction_of_a_sample(delay: float) -> None:
    ref = _signal(T)
    meas = _signal(T - delay)  # exact fractional delay
    got = cross_correlation_delay(ref, meas, DT)
    assert got == pytest.approx(delay, abs=1e-3 * DT)


@pytest.mark.parametrize("delay", [0.0, 0.0066, 0.0251, -0.0043])
def test_fitted_delay_is_recovered_to_a_fraction_of_a_sample(delay: float) -> None:
    meas = 0.95 * _signal(T - delay) + 0.002
    assert fitted_delay(_signal(T), meas, DT) == pytest.approx(delay, abs=1e-2 * DT)


def test_fitted_delay_holds_on_a_trend_where_the_correlation_peak_moves() -> None:
    # a slow approach (the static deflection under a train) with a small ripple, tracked
    # 0.2 ms late with 0.5 % of error of its own
    ramp = 0.004 * np.clip(T / 6.0, 0.0, 1.0) ** 2

    def x(t: np.ndarray) -> np.ndarray:
        return 0.004 * np.clip(t / 6.0, 0.0, 1.0) ** 2 + 2e-4 * np.sin(2 * np.pi * 1.3 * t)

    err = 0.005 * np.std(ramp) * np.sin(2 * np.pi * 0.4 * T + 1.0)
    meas = x(T - 0.0002) + err
    assert fitted_delay(x(T), meas, DT) == pytest.approx(0.0002, abs=0.1e-3)


def test_delay_ignores_scale_and_offset() -> None:
    ref = _signal(T)
    meas = 0.9 * _signal(T - 0.01) + 0.003
    assert cross_correlation_delay(ref, meas, DT) == pytest.approx(0.01, abs=1e-3 * DT)


def test_nrmse_normalisations() -> None:
    ref = np.sin(2 * np.pi * T)  # range 2, rms 1/√2, peak 1
    meas = ref + 0.01  # constant error: rms 0.01
    assert nrmse(ref, meas) == pytest.approx(0.005, rel=1e-3)
    assert nrmse(ref, meas, "rms") == pytest.approx(0.01 * np.sqrt(2), rel=1e-3)
    assert nrmse(ref, meas, "peak") == pytest.approx(0.01, rel=1e-3)
    assert nrmse(ref, ref) == 0.0
    with pytest.raises(ValueError, match="normalisation"):
        nrmse(ref, meas, "max")  # type: ignore[arg-type]


def test_peak_errors() -> None:
    ref = np.array([0.0, 1.0, -2.0, 0.5])
    est = np.array([0.1, 1.0, -2.2, 0.5])
    assert peak_error(ref, est) == pytest.approx(0.2 / 2.0)
    assert peak_value_error(ref, est) == pytest.approx(0.1)
    assert peak_value_error(ref, 0.5 * ref) == pytest.approx(-0.5)


def test_tracking_metrics_bundle() -> None:
    ref = _signal(T)
    m = tracking_metrics(ref, _signal(T - 0.02), DT)
    assert m.delay == pytest.approx(0.02, abs=1e-3 * DT)
    assert m.nrmse == nrmse(ref, _signal(T - 0.02))
    assert m.nrmse_rms > m.nrmse and m.peak_error > 0


def test_bad_signals_are_rejected() -> None:
    ref = _signal(T)
    with pytest.raises(ValueError, match="length"):
        nrmse(ref, ref[:-1])
    with pytest.raises(ValueError, match="finite"):
        peak_error(ref, np.where(T > 1, np.nan, ref))
    with pytest.raises(ValueError, match="constant"):
        cross_correlation_delay(ref, np.ones_like(ref), DT)
    with pytest.raises(ValueError, match="too short"):
        cross_correlation_delay(ref[:100], ref[:100], DT, max_lag=0.2)
    with pytest.raises(ValueError, match="zero"):
        nrmse(np.zeros(10), np.ones(10))


def test_nstd_error_ignores_an_offset_and_scales_with_the_error() -> None:
    r = _signal(T)
    assert nstd_error(r, r + 0.5) == pytest.approx(0.0, abs=1e-12)
    assert nstd_error(r, 1.1 * r) == pytest.approx(0.1, rel=1e-9)
    with pytest.raises(ValueError, match="flat"):
        nstd_error(np.ones(10), np.arange(10.0))


def test_rms_value_error_is_the_signed_level_difference() -> None:
    r = _signal(T)
    assert rms_value_error(r, 0.94 * r) == pytest.approx(-0.06, rel=1e-9)
    # a delay changes no level, though its pointwise error is large
    shifted = _signal(T - 0.05)
    assert abs(rms_value_error(r, shifted)) < 0.01
    assert peak_error(r, shifted) > 0.2


def test_benchmark_criteria_take_each_error_from_its_own_pair() -> None:
    x_t = _signal(T)
    x_m = _signal(T - 0.004)  # 4 ms behind the target
    u_ref = 1.02 * x_t
    a_ref = _signal(2 * T)
    v_ref = _signal(0.5 * T)
    j = benchmark_criteria(x_t, x_m, u_ref, 1.05 * a_ref, a_ref, v_ref, v_ref, DT)
    assert set(j) == set(BENCHMARK_CRITERIA)
    assert j["J1"] == pytest.approx(0.004, abs=1e-4)
    assert j["J2"] == pytest.approx(nstd_error(x_t, x_m))
    assert j["J3"] == pytest.approx(peak_error(x_t, x_m))
    assert j["J4"] == pytest.approx(nstd_error(u_ref, x_m))
    assert j["J5"] == pytest.approx(peak_error(u_ref, x_m))
    assert j["J6"] == pytest.approx(0.05, rel=1e-9)
    assert j["J8"] == pytest.approx(0.05, rel=1e-9)
    assert j["J7"] == 0.0 and j["J9"] == 0.0


def test_switch_times_are_placed_and_signed() -> None:
    x = np.zeros(100)
    x[10:30] = 2.0
    x[50:] = 2.0
    t, d = switch_times(x, DT)
    np.testing.assert_allclose(t, [9.5 * DT, 29.5 * DT, 49.5 * DT])
    assert d.tolist() == [1, -1, 1]
    t, d = switch_times(np.ones(10), DT)
    assert t.size == 0


def test_switching_timing_measures_a_late_law_and_its_chatter() -> None:
    ref = np.zeros(2000)
    for k0 in range(100, 2000, 200):
        ref[k0 : k0 + 100] = 1.0
    late = np.concatenate((np.zeros(3), ref[:-3]))  # every switch 3 steps late
    s = switching_timing(ref, late, DT)
    assert s.n_reference == s.n_hybrid == 19
    assert s.matched == 1.0 and s.spurious == 0.0
    assert s.bias == pytest.approx(3 * DT) and s.mean_abs == pytest.approx(3 * DT)
    chatter = late.copy()
    chatter[150:152] = 0.0  # one extra off-on pair inside an on stretch
    c = switching_timing(ref, chatter, DT)
    assert c.n_hybrid == s.n_hybrid + 2
    assert c.spurious == pytest.approx(2 / 19)
    far = np.concatenate((np.zeros(50), ref[:-50]))  # 100 ms off: outside the 20 ms window
    assert switching_timing(ref, far, DT).matched == 0.0
    # one hybrid switch answers one reference switch only
    ref2 = np.zeros(200)
    ref2[50:60] = 1.0
    ref2[70:80] = 1.0
    one = np.zeros(200)
    one[52:78] = 1.0
    m = switching_timing(ref2, one, DT)
    assert m.n_reference == 4 and m.n_hybrid == 2
    assert m.matched == 0.5 and m.spurious == 0.0
    with pytest.raises(ValueError, match="never switches"):
        switching_timing(np.zeros(10), ref[:10], DT)


def test_rms_by_band_finds_each_tone_in_its_band_and_the_bands_sum_to_the_variance() -> None:
    dt = 0.002
    t = np.arange(5000) * dt  # 10 s: each tone a whole number of periods
    x = 0.5 + 3.0 * np.sin(2 * np.pi * 4.0 * t) + 1.0 * np.sin(2 * np.pi * 60.0 * t)
    got = rms_by_band(x, dt, [0, 2, 10, 50, 250])
    want = [0.0, 3.0 / np.sqrt(2), 0.0, 1.0 / np.sqrt(2)]  # the mean is not in any band
    np.testing.assert_allclose(got, want, atol=1e-9)
    noise = np.random.default_rng(0).standard_normal(4001)  # odd length, every bin
    assert np.sum(rms_by_band(noise, dt, [0, 7, 100, 250]) ** 2) == pytest.approx(np.var(noise))
    with pytest.raises(ValueError, match="ascend"):
        rms_by_band(x, dt, [10, 2])


def test_reversal_share_tells_an_error_at_the_reversals_from_one_spread_over_the_run() -> None:
    dt = 0.002
    t = np.arange(2500) * dt
    v = np.cos(2 * np.pi * 1.0 * t)  # reverses at 0.25, 0.75 … 4.75 s: 10 sign changes
    at_turns = np.where(np.abs(v) < 0.05, 1.0, 0.0)  # an error only within 8 ms of a turn
    spread = np.random.default_rng(1).standard_normal(t.size)
    a = reversal_share(at_turns, v, dt, window=0.01)
    b = reversal_share(spread, v, dt, window=0.01)
    assert a.reversals == b.reversals == 10
    # ±10 ms about each flip between samples k and k+1: k−5 … k+6, 12 samples of 2500
    assert a.time == b.time == pytest.approx(10 * 12 / 2500)
    assert a.energy == 1.0 and a.largest == 1.0
    assert b.energy == pytest.approx(b.time, rel=0.3) and b.largest < 0.3
    rest = reversal_share(spread, np.zeros_like(v), dt)  # a rig at rest never reverses
    assert (rest.reversals, rest.time, rest.energy, rest.largest) == (0, 0.0, 0.0, 0.0)
