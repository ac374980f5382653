"""Adaptive time series (ATS) delay compensation (Chae, Kazemibidokhti & Ricles 2013).

The actuator's measured displacement is modelled as a scaled, delayed command,
x_m(t) = A·u(t − τ). Its second-order Taylor inverse gives the command

    u_c(k) = a0·x_t(k) + a1·ẋ_t(k) + a2·ẍ_t(k),    a0 = 1/A, a1 = τ/A, a2 = τ²/(2A),

from the target displacement x_t and its velocity and acceleration. The coefficients are
identified online, every sample, by ordinary least squares of the past commands on the
measured response over a moving window (domain.md §1, after the authors' OpenFresco Simulink
model ``ATS_setup.m`` / ``RT_TestMV_ATS.slx``):

    a = argmin ‖X_m·a − U_c‖²,    X_m = [x_m, ẋ_m, ẍ_m] (q × 3),  U_c (q × 1)

- command and measurement pass through the same low-pass filter (6th-order Butterworth,
  20 Hz, zero-order-hold discretised as the authors' ``c2d``) so the filter lag cancels;
  ẋ_m and ẍ_m are backward differences of the filtered x_m;
- the window is t_l = 1 s, thinned to every SN-th sample, one row per 8 ms (SN = 4 at 500 Hz,
  8 at 1 kHz: q = 125 rows);
- a fit that is singular or not finite keeps the previous coefficients;
- adaptation starts when |x_m| first exceeds a threshold (0.25 mm) and stays on;
- each coefficient moves by at most MRC_i per sample and stays inside a box; MRC_i is a rate
  per second times dt, (0.2, 0.005, 1e-4) at 500 Hz, so the coefficients may move as fast per
  second at any loop rate.

Cost per sample: the window is held as SN interleaved ring buffers of q rows
``[x_m, ẋ_m, ẍ_m, u_c]`` (sample k goes to ring ``k mod SN``, whose rows are then exactly the
thinned window ending at k). A refit is one (4 × q)·(q × 4) product into a preallocated Gram
matrix, exact and free of the drift of running sums, and a scaled 3 × 3 Cholesky solve in plain
floats. The two filters advance together in one matrix product. No arrays are allocated per
sample.

In the loop, per step k: ``u_c = ats.command(x_t, v_t)``, send u_c to the actuator, read
``x_m``, then ``ats.observe(x_m)``; the coefficients fitted from that pair shape the next
command.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import scipy.signal
from numpy.typing import ArrayLike, NDArray

from substructures.controller.actuator import Actuator
from substructures.controller.lti import Lti, tf
from substructures.params import AtsParams

__all__ = ["Ats", "TrackingResult", "butterworth_lowpass", "simulate_tracking"]

FloatArray = NDArray[np.float64]

_PIVOT_TOL = 1e-10
"""Smallest Cholesky pivot of the unit-diagonal (scaled) normal matrix accepted as regular."""


def butterworth_lowpass(order: int, cutoff_hz: float, dt: float) -> Lti:
    """Analog Butterworth low-pass, discretised with a zero-order hold at ``dt`` (s).

    This is the authors' filter: ``butter(order, 2π·fc, 's')`` followed by ``c2d``.

    Parameters
    ----------
    order
        Filter order (-).
    cutoff_hz
        -3 dB frequency of the analog prototype (Hz); below the Nyquist frequency.
    dt
        Sample time (s).
    """
    if not 0 < cutoff_hz < 0.5 / dt:
        raise ValueError(f"cut-off {cutoff_hz} Hz must lie in (0, {0.5 / dt:g}) Hz at dt = {dt}")
    b, a = scipy.signal.butter(order, 2 * np.pi * cutoff_hz, btype="low", analog=True)
    return tf(b, a).sample(dt)


class Ats:
    """ATS compensator: command from the target, coefficients from command and measurement.

    Parameters
    ----------
    params
        Window, filter, trigger, rate limits, bounds and initial coefficients.
    dt
        Loop step (s).

    Attributes
    ----------
    filter : Lti
        The discrete low-pass applied to both command and measurement.
    thinning : int
        SN, the samples between two rows of the thinned window (-).
    q : int
        Rows of the thinned window (-).
    max_step : tuple of float
        MRC, the largest change of (a0 (-), a1 (s), a2 (s²)) per sample.
    n_fits : int
        Accepted refits so far (-).
    n_singular : int
        Refits rejected as singular or not finite (coefficients kept) (-).
    n_invalid : int
        Measurements rejected as not finite (coefficients kept, filter fed the last valid
        measurement) (-).
    """

    __slots__ = (
        "_F",
        "_G",
        "_a0",
        "_a1",
        "_a2",
        "_fw",
        "_fz",
        "_g",
        "_idx",
        "_k",
        "_lim",
        "_nf",
        "_ring",
        "_ringT",
        "_rings",
        "_u_last",
        "_v_prev",
        "_x_prev",
        "_xf1",
        "_xf2",
        "_xm_valid",
        "active",
        "dt",
        "filter",
        "max_step",
        "n_fits",
        "n_invalid",
        "n_singular",
        "params",
        "q",
        "thinning",
    )

    def __init__(self, params: AtsParams | None = None, dt: float = 0.002) -> None:
        p = AtsParams() if params is None else params
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive step (s), got {dt}")
        self.params = p
        self.dt = float(dt)
        n_window = round(p.window / self.dt)
        sn = max(1, round(p.thinning_s / self.dt))
        self.thinning = sn
        self.q = n_window // sn
        if self.q < 3:
            raise ValueError(
                f"window {p.window} s at dt = {dt} s thinned by {sn} (thinning_s = "
                f"{p.thinning_s} s) leaves {self.q} rows; the fit needs at least 3"
            )
        self.filter = butterworth_lowpass(p.filter_order, p.filter_cutoff_hz, self.dt)
        nf = self.filter.order
        self._nf = nf
        F = np.empty((nf + 1, nf + 1))
        F[:nf, :nf] = self.filter.A
        F[:nf, nf] = self.filter.B
        F[nf, :nf] = self.filter.C
        F[nf, nf] = self.filter.D
        self._F = F
        # two filter channels as columns: 0 command, 1 measurement; ping-pong buffers
        self._fz = np.zeros((nf + 1, 2))
        self._fw = np.zeros((nf + 1, 2))
        self._ring = np.zeros((sn, self.q, 4))
        self._rings = [self._ring[c] for c in range(sn)]
        self._ringT = [r.T for r in self._rings]
        self._G = np.zeros((4, 4))
        self._g = self._G.ravel()
        self._idx = [0] * sn
        lo = (p.a0_bounds[0], p.a1_bounds[0], p.a2_bounds[0])
        hi = (p.a0_bounds[1], p.a1_bounds[1], p.a2_bounds[1])
        self.max_step = (
            p.max_rate_per_s[0] * self.dt,
            p.max_rate_per_s[1] * self.dt,
            p.max_rate_per_s[2] * self.dt,
        )
        self._lim = (lo, hi, self.max_step)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the initial coefficients with empty filters and window."""
        self._a0, self._a1, self._a2 = self.params.initial
        self._fz[:] = 0.0
        self._fw[:] = 0.0
        self._ring[:] = 0.0
        for c in range(len(self._idx)):
            self._idx[c] = 0
        self._k = 0
        self._xf1 = 0.0
        self._xf2 = 0.0
        self._u_last = 0.0
        self._xm_valid = 0.0
        self._x_prev = math.nan
        self._v_prev = math.nan
        self.active = False
        self.n_fits = 0
        self.n_singular = 0
        self.n_invalid = 0

    @property
    def coefficients(self) -> tuple[float, float, float]:
        """Current (a0 (-), a1 (s), a2 (s²))."""
        return (self._a0, self._a1, self._a2)

    @property
    def amplitude(self) -> float:
        """Estimated plant amplitude factor A = 1/a0 (-)."""
        return 1.0 / self._a0

    @property
    def delay(self) -> float:
        """Estimated plant delay τ = a1/a0 (s)."""
        return self._a1 / self._a0

    # ------------------------------------------------------------------ per step
    def command(self, x_t: float, v_t: float | None = None, a_t: float | None = None) -> float:
        """The compensated command u_c (m) for target ``x_t`` (m).

        Parameters
        ----------
        x_t
            Target displacement (m).
        v_t
            Target velocity (m/s), preferably from the numerical substructure; if omitted, the
            backward difference of ``x_t``.
        a_t
            Target acceleration (m/s²); if omitted, the backward difference of ``v_t``.
            Differences start at zero on the first call.
        """
        dt = self.dt
        if v_t is None:
            xp = self._x_prev
            v_t = 0.0 if xp != xp else (x_t - xp) / dt
        if a_t is None:
            vp = self._v_prev
            a_t = 0.0 if vp != vp else (v_t - vp) / dt
        self._x_prev = x_t
        self._v_prev = v_t
        u = self._a0 * x_t + self._a1 * v_t + self._a2 * a_t if self.params.enabled else x_t
        self._u_last = u
        return u

    def observe(self, x_m: float) -> bool:
        """Take the measured displacement ``x_m`` (m) that answers the last command.

        Filters the (command, measurement) pair, appends it to the window and, once adaptation
        is on, refits the coefficients. Returns True when the coefficients were refitted.
        A non-finite ``x_m`` is counted in :attr:`n_invalid`, the filter is fed the last valid
        measurement and the coefficients are kept.
        """
        valid = x_m - x_m == 0.0
        if valid:
            self._xm_valid = x_m
        else:
            self.n_invalid += 1
            x_m = self._xm_valid
        # both low-pass filters in one product: w = F·z, z = [state; input] per channel
        z = self._fz
        w = self._fw
        nf = self._nf
        z[nf, 0] = self._u_last
        z[nf, 1] = x_m
        np.dot(self._F, z, out=w)
        self._fz = w
        self._fw = z
        uf = w.item(nf, 0)
        xf = w.item(nf, 1)
        idt = 1.0 / self.dt
        xd = (xf - self._xf1) * idt
        xdd = (xf - 2.0 * self._xf1 + self._xf2) * idt * idt
        self._xf2 = self._xf1
        self._xf1 = xf
        # append the row to ring c = k mod SN: its rows are the thinned window ending at k
        c = self._k % len(self._idx)
        self._k += 1
        i = self._idx[c]
        ring = self._rings[c]
        row = ring[i]
        row[0] = xf
        row[1] = xd
        row[2] = xdd
        row[3] = uf
        self._idx[c] = i + 1 if i + 1 < self.q else 0
        if not valid:
            return False
        if not self.active:
            if abs(x_m) <= self.params.threshold:
                return False
            self.active = True
        if not self.params.adaptive:
            return False
        np.dot(self._ringT[c], ring, out=self._G)
        return self._refit(self._g.tolist())

    def _refit(self, g: list[float]) -> bool:
        """Solve the normal equations in ``g`` (row-major 4 × 4 Gram of [X_m, U_c])."""
        # Jacobi scaling to a unit diagonal, then Cholesky of the 3 × 3 block
        g00, g01, g02, b0 = g[0], g[1], g[2], g[3]
        g11, g12, b1 = g[5], g[6], g[7]
        g22, b2 = g[10], g[11]
        if not (g00 > 0.0 and g11 > 0.0 and g22 > 0.0):
            self.n_singular += 1
            return False
        s0 = 1.0 / math.sqrt(g00)
        s1 = 1.0 / math.sqrt(g11)
        s2 = 1.0 / math.sqrt(g22)
        h01 = g01 * s0 * s1
        h02 = g02 * s0 * s2
        h12 = g12 * s1 * s2
        d1 = 1.0 - h01 * h01
        if not d1 > _PIVOT_TOL:
            self.n_singular += 1
            return False
        l11 = math.sqrt(d1)
        l21 = (h12 - h02 * h01) / l11
        d2 = 1.0 - h02 * h02 - l21 * l21
        if not d2 > _PIVOT_TOL:
            self.n_singular += 1
            return False
        l22 = math.sqrt(d2)
        # forward: L y = c (L00 = 1, L10 = h01, L20 = h02)
        y0 = b0 * s0
        y1 = (b1 * s1 - h01 * y0) / l11
        y2 = (b2 * s2 - h02 * y0 - l21 * y1) / l22
        # back: Lᵀ x = y, then undo the scaling
        x2 = y2 / l22
        x1 = (y1 - l21 * x2) / l11
        x0 = y0 - h01 * x1 - h02 * x2
        f0 = x0 * s0
        f1 = x1 * s1
        f2 = x2 * s2
        if not (f0 - f0 == 0.0 and f1 - f1 == 0.0 and f2 - f2 == 0.0):
            self.n_singular += 1
            return False
        lo, hi, rate = self._lim
        self._a0 = _limit(self._a0, f0, rate[0], lo[0], hi[0])
        self._a1 = _limit(self._a1, f1, rate[1], lo[1], hi[1])
        self._a2 = _limit(self._a2, f2, rate[2], lo[2], hi[2])
        self.n_fits += 1
        return True

    def __repr__(self) -> str:
        a0, a1, a2 = self.coefficients
        return f"Ats(a0={a0:.4f}, a1={a1:.5f} s, a2={a2:.3e} s², active={self.active})"


def _limit(prev: float, new: float, rate: float, lo: float, hi: float) -> float:
    """Move from ``prev`` towards ``new`` by at most ``rate``, then clip to ``[lo, hi]``."""
    d = new - prev
    if d > rate:
        d = rate
    elif d < -rate:
        d = -rate
    v = prev + d
    return lo if v < lo else (hi if v > hi else v)


class TrackingResult(NamedTuple):
    """Result of :func:`simulate_tracking`: arrays over the steps ``k = 0 … n-1``."""

    time: FloatArray
    """Step instants k·dt (s), shape (n,)."""
    target: FloatArray
    """Target displacement x_t (m), shape (n,)."""
    command: FloatArray
    """Command u_c sent to the actuator (m), shape (n,)."""
    measured: FloatArray
    """Measured displacement x_m (m), shape (n,)."""
    coefficients: FloatArray
    """ATS (a0 (-), a1 (s), a2 (s²)) after step k, shape (n, 3)."""


def simulate_tracking(
    target: ArrayLike,
    actuator: Actuator,
    ats: Ats | None = None,
    velocity: ArrayLike | None = None,
    acceleration: ArrayLike | None = None,
) -> TrackingResult:
    """Drive ``actuator`` to follow ``target`` (offline), with or without ATS.

    Per step k: ``u_c = ats.command(x_t, v_t, a_t)`` (or ``u_c = x_t`` without ATS),
    ``x_m = actuator.step(u_c)``, ``ats.observe(x_m)``; exactly the loop's order. Both
    ``actuator`` and ``ats`` are reset first.

    Parameters
    ----------
    target
        Target displacement x_t (m) at steps of ``actuator.dt``, shape (n,).
    actuator
        The plant.
    ats
        The compensator (same ``dt`` as the actuator); None runs uncompensated.
    velocity, acceleration
        Target velocity (m/s) and acceleration (m/s²), shape (n,); differenced if omitted.
    """
    x_t = np.asarray(target, dtype=np.float64).ravel()
    n = x_t.size
    v = None if velocity is None else np.asarray(velocity, dtype=np.float64).ravel()
    a = None if acceleration is None else np.asarray(acceleration, dtype=np.float64).ravel()
    for name, arr in (("velocity", v), ("acceleration", a)):
        if arr is not None and arr.size != n:
            raise ValueError(f"{name} has {arr.size} samples, target has {n}")
    if ats is not None and abs(ats.dt - actuator.dt) > 1e-12:
        raise ValueError(f"ats.dt = {ats.dt} s differs from actuator.dt = {actuator.dt} s")
    actuator.reset()
    u_c = np.empty(n)
    x_m = np.empty(n)
    coef = np.empty((n, 3))
    if ats is None:
        for k in range(n):
            u_c[k] = x_t[k]
            x_m[k] = actuator.step(x_t[k])
        coef[:] = (1.0, 0.0, 0.0)
    else:
        ats.reset()
        xl = x_t.tolist()
        vl = [None] * n if v is None else v.tolist()
        al = [None] * n if a is None else a.tolist()
        for k in range(n):
            u = ats.command(xl[k], vl[k], al[k])
            u_c[k] = u
            m = actuator.step(u)
            x_m[k] = m
            ats.observe(m)
            coef[k] = ats.coefficients
    return TrackingResult(np.arange(n) * actuator.dt, x_t, u_c, x_m, coef)
