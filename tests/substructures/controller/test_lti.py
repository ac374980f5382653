"""Lti: a linear system as a value; discretisation, stepping and inspection against closed forms."""

import dataclasses

import numpy as np
import pytest
import scipy.signal

from substructures.controller.lti import Lti, LtiStepper, simulate, tf


def test_first_order_closed_forms() -> None:
    tau, dt = 0.05, 0.002
    g = tf([2.0], [tau, 1.0])
    assert g.order == 1 and not g.is_discrete
    assert g.dc_gain() == pytest.approx(2.0, rel=1e-12)
    np.testing.assert_allclose(g.poles(), [-1 / tau], rtol=1e-12)
    gd = g.sample(dt)
    e = np.exp(-dt / tau)
    np.testing.assert_allclose(gd.poles(), [e], rtol=1e-12)
    # ZOH: y[k+1] = e·y[k] + 2(1 − e)·u[k]
    r = simulate(gd, np.ones(50))
    expected = 2.0 * (1.0 - e ** np.arange(50))
    np.testing.assert_allclose(r.outputs, expected, rtol=1e-12, atol=1e-14)
    assert gd.dc_gain() == pytest.approx(2.0, rel=1e-12)
    # phase delay of a lag: atan(ωτ)/ω
    f = 3.0
    w = 2 * np.pi * f
    assert g.equivalent_delay(f) == pytest.approx(np.arctan(w * tau) / w, rel=1e-9)


def test_a_system_is_a_value() -> None:
    g = tf([1.0], [1.0, 3.0, 2.0])
    gd = g.sample(0.01)
    assert g.dt == 0.0 and gd.dt == 0.01 and gd is not g
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.dt = 0.1  # type: ignore[misc]
    with pytest.raises(ValueError):
        g.A[0, 0] = 1.0  # read-only array
    np.testing.assert_allclose(np.sort(g.poles().real), [-2.0, -1.0], rtol=1e-12)


def test_discrete_pure_delay_unwraps_past_minus_pi() -> None:
    dt = 0.01
    d = tf([1.0], [1.0, 0.0, 0.0, 0.0], dt=dt)  # z^-3
    for f in (1.0, 20.0, 40.0):  # 40 Hz: phase −7.5 rad
        assert d.equivalent_delay(f) == pytest.approx(3 * dt, rel=1e-9)
    assert d.is_stable()


def test_second_order_frequencies_and_damping() -> None:
    fn, zeta = 12.0, 0.3
    wn = 2 * np.pi * fn
    g = tf([wn**2], [1.0, 2 * zeta * wn, wn**2])
    f, z = g.natural_frequencies()
    np.testing.assert_allclose(f, [fn], rtol=1e-12)
    np.testing.assert_allclose(z, [zeta], rtol=1e-12)
    fd, zd = g.sample(0.002).natural_frequencies()  # s = ln(z)/dt maps back exactly
    np.testing.assert_allclose(fd, [fn], rtol=1e-9)
    np.testing.assert_allclose(zd, [zeta], rtol=1e-9)


def test_balanced_realisation_keeps_the_transfer_function() -> None:
    num = [2.13e13]
    den = [29.1, 12578.13, 8419895.93, 2328650726.5, 543706793000.0, 21692700000000.0]
    g = tf(num, den)
    f = np.array([0.1, 1.0, 7.0, 47.0, 67.0, 150.0])
    s = 2j * np.pi * f
    direct = np.polyval(num, s) / np.polyval(den, s)
    np.testing.assert_allclose(g.freq_response(f), direct, rtol=1e-9)
    n2, d2 = g.tf()
    np.testing.assert_allclose(n2 / d2[-1], np.array(num) / den[-1], rtol=1e-9)


def test_widely_spread_coefficients_keep_their_order() -> None:
    """A 6th-order Butterworth at 20 Hz: den runs from 1 to 3.9e12; nothing may be dropped."""
    b, a = scipy.signal.butter(6, 2 * np.pi * 20.0, analog=True)
    g = tf(b, a)
    assert g.order == 6 and g.zeros().size == 0
    f = np.array([1.0, 20.0, 40.0])
    s = 2j * np.pi * f
    np.testing.assert_allclose(g.freq_response(f), np.polyval(b, s) / np.polyval(a, s), rtol=1e-9)
    assert tf([1.0, 4.0], [1.0, 6.0, 25.0, 30.0]).zeros() == pytest.approx([-4.0])


def test_stepper_matches_simulate_and_scipy_dlsim() -> None:
    g = tf([1.0, 4.0], [1.0, 6.0, 25.0, 30.0]).sample(0.01)
    rng = np.random.default_rng(1)
    u = rng.standard_normal(400)
    st = g.stepper()
    y = np.array([st.step(float(v)) for v in u])
    np.testing.assert_allclose(y, simulate(g, u).outputs, rtol=1e-12, atol=1e-14)
    ss = scipy.signal.tf2ss([1.0, 4.0], [1.0, 6.0, 25.0, 30.0])
    _, yd, _ = scipy.signal.dlsim(scipy.signal.cont2discrete(ss, 0.01), u)
    np.testing.assert_allclose(y, yd[:, 0], rtol=1e-9, atol=1e-12)
    st.reset()
    again = np.array([st.step(float(v)) for v in u])
    np.testing.assert_array_equal(again, y)


def test_stepper_reuses_two_buffers() -> None:
    st = tf([1.0], [1.0, 1.0]).sample(0.1).stepper()
    ids = {id(st._z), id(st._w)}
    for _ in range(10):
        out = st.step(1.0)
        assert type(out) is float
        assert {id(st._z), id(st._w)} == ids


def test_static_gain_and_feedthrough() -> None:
    g = tf([3.0], [2.0])
    assert g.order == 0 and g.dc_gain() == 1.5
    gd = g.sample(0.1)
    assert LtiStepper(gd).step(2.0) == 3.0
    h = tf([1.0, 0.0], [1.0, 1.0]).sample(0.1)  # D = 1: y[0] = u[0]
    assert h.stepper().step(1.0) == pytest.approx(1.0)


def test_bad_systems_are_rejected() -> None:
    with pytest.raises(ValueError, match="improper"):
        tf([1.0, 0.0, 0.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="zero"):
        tf([1.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        tf([np.nan], [1.0, 1.0])
    g = tf([1.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="already discrete"):
        g.sample(0.1).sample(0.1)
    with pytest.raises(ValueError, match="positive"):
        g.sample(0.0)
    with pytest.raises(ValueError, match="discrete"):
        simulate(g, [1.0])
    with pytest.raises(ValueError, match="discrete"):
        g.stepper()
    with pytest.raises(ValueError, match="pole at DC"):
        tf([1.0], [1.0, 0.0]).dc_gain()


def test_unstable_systems_are_named() -> None:
    g = tf([1.0], [1.0, -2.0])
    assert not g.is_stable()
    with pytest.raises(ValueError, match=r"plant is unstable: pole\(s\) 2"):
        g.require_stable("plant")
    gd = tf([1.0], [1.0, -1.5], dt=0.01)
    assert not gd.is_stable()
    with pytest.raises(ValueError, match="unit circle"):
        gd.require_stable()
    assert isinstance(tf([1.0], [1.0, 2.0]).require_stable(), Lti)


@pytest.mark.parametrize(
    ("num", "den"),
    [
        ([2.0], [0.05, 1.0]),
        ([1.0, 4.0], [1.0, 6.0, 25.0, 30.0]),
        ([3.0, 0.0, 1.0], [2.0, 5.0, 7.0]),  # biproper, den not monic
        ([1.0], [1.0, 2 * 0.3 * 80.0, 80.0**2, 0.0]),  # an integrator
    ],
)
def test_conversions_equal_scipy_signal(num: list[float], den: list[float]) -> None:
    """tf2ss, ss2tf and the zero-order hold are written out (scipy.signal's import is slow in
    every node's start): they give scipy.signal's answers."""
    from substructures.controller.lti import _ss2tf, _tf2ss, _zoh

    n, d = np.asarray(num), np.asarray(den)
    A, B, C, D = _tf2ss(n, d)
    sA, sB, sC, sD = scipy.signal.tf2ss(n, d)
    np.testing.assert_allclose(A, sA, rtol=1e-15, atol=0)
    np.testing.assert_allclose(B, sB[:, 0], rtol=1e-15, atol=0)
    np.testing.assert_allclose(C, sC[0], rtol=1e-15, atol=0)
    assert float(sD[0, 0]) == pytest.approx(D, rel=1e-15)
    tn, td = _ss2tf(A, B, C, D)
    snum, sden = scipy.signal.ss2tf(sA, sB, sC, sD)
    np.testing.assert_allclose(tn, snum[0], rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(td, sden, rtol=1e-13, atol=0)
    Ad, Bd = _zoh(A, B, 0.002)
    sAd, sBd, *_ = scipy.signal.cont2discrete((sA, sB, sC, sD), 0.002, method="zoh")
    np.testing.assert_allclose(Ad, sAd, rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(Bd, sBd[:, 0], rtol=1e-14, atol=1e-18)
    # and through the public surface: the sampled system responds as scipy's
    u = np.sin(np.arange(200) * 0.05)
    bn, bd, _ = scipy.signal.cont2discrete((n, d), 0.002, method="zoh")
    ours = simulate(tf(num, den).sample(0.002), u).outputs
    np.testing.assert_allclose(ours, scipy.signal.lfilter(bn[0], bd, u), rtol=1e-7, atol=1e-12)


def test_other_discretisations_are_scipy_signals() -> None:
    g = tf([1.0], [0.05, 1.0])
    gd = g.sample(0.01, method="bilinear")
    bn, bd, _ = scipy.signal.cont2discrete(([1.0], [0.05, 1.0]), 0.01, method="bilinear")
    num, den = gd.tf()
    np.testing.assert_allclose(den, bd, rtol=1e-12)
    np.testing.assert_allclose(num, bn[0], rtol=1e-12)
