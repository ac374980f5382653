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
  each row is centred on the sample before the newest: x_m(k−1), ẋ_m and ẍ_m by central
  differences at k−1, beside the filtered u_c(k−1), so no derivative lags the displacement it
  is fitted beside (backward differences lag by half and one sample, which biases a1 and a2
  and leaves a residual delay of the order of a sample);
- the target's ẋ_t and ẍ_t, where not given, are second-order backward differences (no lag to
  first order in dt), to match;
- the start is safe on any plant. The lead a1·ẋ_t + a2·ẍ_t of a prior is a gain at high
  frequency (ẍ_t differenced gains about 4/dt² at the Nyquist rate, ẋ_t 2/dt through x_m's
  difference), and the velocity ẋ_t of a numerical substructure answers the coupling force
  within a step: against an actuator without lag the loop force → ẋ_t (→ ẍ_t) → u_c → x_m →
  damper force has a gain beyond one with a 25 ms prior, and the command oscillates with
  alternating sign until an interlock trips. So the command carries no lead until adaptation
  is on (u_c = x_t), then the lead of the fitted coefficients is faded in linearly over
  ``lead_fade_s`` (a lead switched on at once is a step of the command); the coefficients
  start from the prior (a0 = 1, a1 = the expected delay, a2 = ``initial_a2``, 0) and reach the
  plant's within a few samples at the rate limits, against a plant without lag a1 ≈ a sample
  and a2 ≈ 0 before the lead has grown. With ``adaptive = False`` the fixed coefficients are
  applied from the first step, as given;
- the window is t_l = 1 s, thinned to every SN-th sample, one row per 8 ms (SN = 4 at 500 Hz,
  8 at 1 kHz: q = 125 rows);
- a fit that is singular or not finite keeps the previous coefficients;
- adaptation starts when |x_m| first exceeds a threshold and stays on: 0.1 mm, six times the
  benchmark's displacement noise (the authors' 0.25 mm leaves the actuator uncompensated
  longer, now that the lead waits for it: J2 1.9 % against 1.0 % on the nominal plant over
  the route's first 6 s);
- each coefficient moves by at most MRC_i per sample and stays inside a box; MRC_i is a rate
  per second times dt, (0.2, 0.005, 1e-4) at 500 Hz, so the coefficients may move as fast per
  second at any loop rate.

Cost per sample: the window is held as SN interleaved ring buffers of q rows
``[x_m, ẋ_m, ẍ_m, u_c]`` (sample k goes to ring ``k mod SN``, whose rows are then exactly the
thinned window ending at k). A refit sums the normal equations over the q rows afresh, exact
and free of the drift of running sums, and solves them by a scaled 3 × 3 Cholesky. The whole
measurement step (both filters, the window, the refit) is one compiled kernel,
:func:`~substructures.controller.kernels.ats_observe`, on arrays made once.

In the loop, per step k: ``u_c = ats.command(x_t, v_t)``, send u_c to the actuator, read
``x_m``, then ``ats.observe(x_m)``; the coefficients fitted from that pair shape the next
command.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from substructures.controller.actuator import Actuator
from substructures.controller.kernels import (
    ATS_A0,
    ATS_A1,
    ATS_A2,
    ATS_ACTIVE,
    ATS_ADAPTIVE,
    ATS_DT,
    ATS_HI,
    ATS_LO,
    ATS_N_FITS,
    ATS_N_INVALID,
    ATS_N_SINGULAR,
    ATS_PIVOT_TOL,
    ATS_RATE,
    ATS_THRESHOLD,
    ATS_U_LAST,
    ats_observe,
)
from substructures.controller.lti import Lti, tf
from substructures.params import AtsParams

__all__ = ["Ats", "Compensator", "TrackingResult", "butterworth_lowpass", "simulate_tracking"]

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
    b, a = _butter_analog(order, 2 * np.pi * cutoff_hz)
    return tf(b, a).sample(dt)


def _butter_analog(order: int, wc: float) -> tuple[FloatArray, FloatArray]:
    """``(b, a)`` of the analog Butterworth low-pass of ``order`` and cut-off ``wc`` (rad/s),
    as :func:`scipy.signal.butter` with ``analog=True`` (poles evenly on the left half of the
    circle of radius ``wc``, no zeros, unit gain at DC). Not imported from scipy.signal for the
    reason :mod:`substructures.controller.lti` gives (its import's cost in every node start)."""
    poles = -np.exp(1j * np.pi * np.arange(-order + 1, order, 2) / (2 * order)) * wc
    return np.array([wc**order]), np.real(np.poly(poles))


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
    """

    __slots__ = (
        "_consts",
        "_filt",
        "_fs",
        "_fw",
        "_fz",
        "_idx",
        "_is",
        "_lead_i",
        "_lead_n",
        "_ring",
        "_v_prev",
        "_v_prev2",
        "_x_prev",
        "_x_prev2",
        "dt",
        "filter",
        "max_step",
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
        filt = np.empty((nf + 1, nf + 1))
        filt[:nf, :nf] = self.filter.A
        filt[:nf, nf] = self.filter.B
        filt[nf, :nf] = self.filter.C
        filt[nf, nf] = self.filter.D
        self._filt = filt
        # two filter channels as columns: 0 command, 1 measurement
        self._fz = np.zeros((nf + 1, 2))
        self._fw = np.zeros((nf + 1, 2))
        self._ring = np.zeros((sn, self.q, 4))
        self._idx = np.zeros(sn, dtype=np.int64)
        self._fs = np.zeros(8)  # the kernel's float state (kernels.ATS_A0 ...)
        self._is = np.zeros(5, dtype=np.int64)  # its integer state (kernels.ATS_K ...)
        c = np.zeros(13)
        c[ATS_DT] = self.dt
        c[ATS_THRESHOLD] = p.threshold
        c[ATS_ADAPTIVE] = float(p.adaptive)
        c[ATS_LO : ATS_LO + 3] = (p.a0_bounds[0], p.a1_bounds[0], p.a2_bounds[0])
        c[ATS_HI : ATS_HI + 3] = (p.a0_bounds[1], p.a1_bounds[1], p.a2_bounds[1])
        self.max_step = (
            p.max_rate_per_s[0] * self.dt,
            p.max_rate_per_s[1] * self.dt,
            p.max_rate_per_s[2] * self.dt,
        )
        c[ATS_RATE : ATS_RATE + 3] = self.max_step
        c[ATS_PIVOT_TOL] = _PIVOT_TOL
        self._consts = c
        self._lead_n = max(1, round(p.lead_fade_s / self.dt))
        self.reset()
        # compile the measurement step's kernel (or load it from numba's cache) now, not in a
        # loop's step
        self.observe(0.0)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the initial coefficients with empty filters and window."""
        self._fs.fill(0.0)
        self._fs[ATS_A0 : ATS_A2 + 1] = self.params.initial
        self._is.fill(0)
        self._fz.fill(0.0)
        self._fw.fill(0.0)
        self._ring.fill(0.0)
        self._idx.fill(0)
        self._x_prev = math.nan
        self._x_prev2 = math.nan
        self._lead_i = 0
        self._v_prev = math.nan
        self._v_prev2 = math.nan

    @property
    def coefficients(self) -> tuple[float, float, float]:
        """Current (a0 (-), a1 (s), a2 (s²))."""
        fs = self._fs
        return (fs.item(ATS_A0), fs.item(ATS_A1), fs.item(ATS_A2))

    @property
    def amplitude(self) -> float:
        """Estimated plant amplitude factor A = 1/a0 (-)."""
        return 1.0 / self._fs.item(ATS_A0)

    @property
    def delay(self) -> float:
        """Estimated plant delay τ = a1/a0 (s)."""
        return self._fs.item(ATS_A1) / self._fs.item(ATS_A0)

    @property
    def active(self) -> bool:
        """Adaptation is on: |x_m| has exceeded the threshold since the reset (latched)."""
        return bool(self._is.item(ATS_ACTIVE))

    @property
    def n_fits(self) -> int:
        """Accepted refits so far (-)."""
        return self._is.item(ATS_N_FITS)

    @property
    def n_singular(self) -> int:
        """Refits rejected as singular or not finite (coefficients kept) (-)."""
        return self._is.item(ATS_N_SINGULAR)

    @property
    def n_invalid(self) -> int:
        """Measurements rejected as not finite (coefficients kept, filter fed the last valid
        measurement) (-)."""
        return self._is.item(ATS_N_INVALID)

    # ------------------------------------------------------------------ per step
    def command(self, x_t: float, v_t: float | None = None, a_t: float | None = None) -> float:
        """The compensated command u_c (m) for target ``x_t`` (m).

        Parameters
        ----------
        x_t
            Target displacement (m).
        v_t
            Target velocity (m/s), preferably from the numerical substructure; if omitted, the
            second-order backward difference of ``x_t``.
        a_t
            Target acceleration (m/s²); if omitted, the second-order backward difference of
            ``v_t``. Differences start at zero on the first call and are first-order on the
            second.
        """
        dt = self.dt
        xp = self._x_prev
        if v_t is None:
            xp2 = self._x_prev2
            if xp != xp:
                v_t = 0.0
            elif xp2 != xp2:
                v_t = (x_t - xp) / dt
            else:
                v_t = (1.5 * x_t - 2.0 * xp + 0.5 * xp2) / dt
        vp = self._v_prev
        if a_t is None:
            vp2 = self._v_prev2
            if vp != vp:
                a_t = 0.0
            elif vp2 != vp2:
                a_t = (v_t - vp) / dt
            else:  # second-order backward difference: no lag to first order in dt
                a_t = (1.5 * v_t - 2.0 * vp + 0.5 * vp2) / dt
        self._x_prev2 = xp
        self._x_prev = x_t
        self._v_prev2 = vp
        self._v_prev = v_t
        fs = self._fs
        p = self.params
        if not p.enabled:
            u = x_t
        elif not p.adaptive:
            u = fs.item(ATS_A0) * x_t + fs.item(ATS_A1) * v_t + fs.item(ATS_A2) * a_t
        elif self._is.item(ATS_ACTIVE):
            # the lead faded in after adaptation switched on (module docstring)
            i = self._lead_i
            w = 1.0 if i >= self._lead_n else i / self._lead_n
            self._lead_i = i + 1
            u = fs.item(ATS_A0) * x_t + w * (fs.item(ATS_A1) * v_t + fs.item(ATS_A2) * a_t)
        else:  # nothing identified yet: no lead
            u = x_t
        fs[ATS_U_LAST] = u
        return u

    def observe(self, x_m: float) -> bool:
        """Take the measured displacement ``x_m`` (m) that answers the last command.

        Filters the (command, measurement) pair, appends it to the window and, once adaptation
        is on, refits the coefficients. Returns True when the coefficients were refitted.
        A non-finite ``x_m`` is counted in :attr:`n_invalid`, the filter is fed the last valid
        measurement and the coefficients are kept. The step is the compiled kernel
        :func:`~substructures.controller.kernels.ats_observe`.
        """
        return ats_observe(
            float(x_m), self._filt, self._fz, self._fw, self._ring, self._idx, self._fs, self._is,
            self._consts,
        )  # fmt: skip

    def __repr__(self) -> str:
        a0, a1, a2 = self.coefficients
        return f"Ats(a0={a0:.4f}, a1={a1:.5f} s, a2={a2:.3e} s², active={self.active})"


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
    """The compensator's coefficients after step k, shape (n, m): the ATS's (a0 (-), a1 (s),
    a2 (s²)), the AMB's (θ0 (-), θ1 (s), θ2 (s²), θ3 (s³)); without one (1, 0, 0)."""


class Compensator(Protocol):
    """What :func:`simulate_tracking` and the loop's controller step call: the ATS or the AMB
    (:class:`~substructures.controller.amb.Amb`)."""

    dt: float

    def reset(self) -> None: ...
    def command(self, x_t: float, v_t: float | None = None, a_t: float | None = None) -> float: ...
    def observe(self, x_m: float) -> bool: ...
    @property
    def coefficients(self) -> tuple[float, ...]: ...


def simulate_tracking(
    target: ArrayLike,
    actuator: Actuator,
    ats: Compensator | None = None,
    velocity: ArrayLike | None = None,
    acceleration: ArrayLike | None = None,
) -> TrackingResult:
    """Drive ``actuator`` to follow ``target`` (offline), with or without compensation.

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
        The compensator, an :class:`Ats` or an :class:`~substructures.controller.amb.Amb` (same
        ``dt`` as the actuator); None runs uncompensated.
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
    coef = np.empty((n, 3 if ats is None else len(ats.coefficients)))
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
