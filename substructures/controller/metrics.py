"""Tracking and accuracy metrics: pure functions on sampled signals.

After the vRTHS benchmark's evaluation criteria (Silva et al. 2020): J1 is the time delay of
the measured signal behind the reference from their cross-correlation, J2 a normalised RMS
error and J3 a normalised peak error. Used for the actuator tracking (x_m against the target
u_ss) and for comparing a hybrid run with its monolithic reference.

Normalisation of the RMS error (state which one a figure uses):

- ``"range"``: RMS(e) / (max x − min x), as Chae et al. (2013) and the Lehigh RTHS papers
  report NRMSE; the default;
- ``"rms"``: RMS(e) / RMS(x), the benchmark's J2;
- ``"peak"``: RMS(e) / max|x|.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "BENCHMARK_CRITERIA",
    "ReversalShare",
    "SwitchTiming",
    "TrackingMetrics",
    "benchmark_criteria",
    "cross_correlation_delay",
    "fitted_delay",
    "nrmse",
    "nstd_error",
    "peak_error",
    "peak_value_error",
    "reversal_share",
    "rms_by_band",
    "rms_value_error",
    "switch_times",
    "switching_timing",
    "tracking_metrics",
]

FloatArray = NDArray[np.float64]
Normalisation = Literal["range", "rms", "peak"]


def _pair(reference: ArrayLike, measured: ArrayLike) -> tuple[FloatArray, FloatArray]:
    r = np.asarray(reference, dtype=np.float64).ravel()
    m = np.asarray(measured, dtype=np.float64).ravel()
    if r.size != m.size:
        raise ValueError(f"signals differ in length: {r.size} and {m.size} samples")
    if r.size < 2:
        raise ValueError("signals need at least 2 samples")
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(m))):
        raise ValueError("signals must be finite")
    return r, m


def _lag_search(
    reference: ArrayLike, measured: ArrayLike, dt: float, max_lag: float
) -> tuple[FloatArray, FloatArray, int, FloatArray, FloatArray, FloatArray]:
    """What both delay estimates start from: the signals with their means removed, the
    largest lag L (samples), the reference's inner stretch ``rs`` (L + 1 samples in from each
    end) with its central difference ``rd``, and their Gram matrix G of the ``α r + β ṙ`` fit.

    Raises
    ------
    ValueError
        As :func:`_pair`, ``dt`` not positive, a record not longer than 2 L + 4 samples, or a
        constant signal.
    """
    r, m = _pair(reference, measured)
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    L = max(1, round(max_lag / dt))
    n = r.size
    if n <= 2 * L + 4:
        raise ValueError(f"record of {n} samples is too short for a ±{L}-sample lag search")
    r = r - r.mean()
    m = m - m.mean()
    if not (np.any(r) and np.any(m)):
        raise ValueError("cannot correlate a constant signal")
    rs = r[L + 1 : n - L - 1]
    rd = 0.5 * (r[L + 2 : n - L] - r[L : n - L - 2])
    G = np.array([[rs @ rs, rs @ rd], [rs @ rd, rd @ rd]])
    return r, m, L, rs, rd, G


def cross_correlation_delay(
    reference: ArrayLike, measured: ArrayLike, dt: float, max_lag: float = 0.1
) -> float:
    """Delay of ``measured`` behind ``reference`` from their cross-correlation (s).

    The correlation ``c(L) = Σ_k r[k]·m[k+L]`` (means removed) is evaluated for lags
    ``|L| ≤ max_lag`` over the same inner stretch of ``reference`` for every lag, so no lag is
    favoured by a longer overlap; its peak gives the whole-sample lag L0. The fraction of a
    sample is then fitted by least squares: with m shifted by L0, ``m ≈ α·r − α·δ·ṙ`` (first
    order in δ, ṙ by central differences), so ``δ = −β/α`` for the fitted ``m ≈ α r + β ṙ``.
    (A parabola through the correlation peak is biased for slow signals, whose peak is flat.)
    Positive: ``measured`` lags.

    Parameters
    ----------
    reference, measured
        Signals at a common sample time, shape (n,).
    dt
        Sample time (s).
    max_lag
        Largest lag searched (s); the signals must be longer than twice this.

    Raises
    ------
    ValueError
        Different lengths, non-finite values, too short a record, or a flat signal.
    """
    r, m, L, rs, rd, G = _lag_search(reference, measured, dt, max_lag)
    n = r.size
    seg = r[L : n - L]
    c = np.array([seg @ m[L + lag : n - L + lag] for lag in range(-L, L + 1)])
    lag0 = int(np.argmax(c)) - L
    # sub-sample refinement on the inner stretch (one sample in from each end for ṙ)
    ms = m[L + 1 + lag0 : n - L - 1 + lag0]
    b = np.array([rs @ ms, rd @ ms])
    frac = 0.0
    if np.linalg.cond(G) < 1e12:
        alpha, beta = np.linalg.solve(G, b)
        if alpha > 0:
            frac = float(np.clip(-beta / alpha, -1.0, 1.0))
    return float((lag0 + frac) * dt)


def fitted_delay(
    reference: ArrayLike, measured: ArrayLike, dt: float, max_lag: float = 0.1
) -> float:
    """Delay of ``measured`` behind ``reference`` by a least-squares fit (s); positive: lags.

    ``m ≈ α·r − α·δ·ṙ`` (means removed, ṙ by central differences) is fitted over the record
    with ``m`` shifted by a whole number of samples L, L moved to the nearest sample of the
    fitted delay until it stays (at most ``max_lag``). It is
    :func:`cross_correlation_delay`'s sub-sample step without its correlation peak, which a
    record with a trend (a train's approach, the static deflection under it) moves by samples
    when the tracking error is a fraction of a per cent: the correlation's peak is that flat.

    Raises
    ------
    ValueError
        As :func:`cross_correlation_delay`.
    """
    r, m, L, rs, rd, G = _lag_search(reference, measured, dt, max_lag)
    n = r.size
    if not np.linalg.cond(G) < 1e12:
        raise ValueError("the reference has too little motion to fit a delay")
    lag, delay = 0, 0.0
    for _ in range(2 * L + 1):
        ms = m[L + 1 + lag : n - L - 1 + lag]
        alpha, beta = np.linalg.solve(G, np.array([rs @ ms, rd @ ms]))
        if not alpha > 0:
            raise ValueError("the measured signal does not follow the reference")
        delay = lag - beta / alpha
        nxt = int(np.clip(round(delay), -L, L))
        if nxt == lag:
            break
        lag = nxt
    return float(delay * dt)


def nrmse(reference: ArrayLike, measured: ArrayLike, normalise: Normalisation = "range") -> float:
    """Normalised RMS error of ``measured`` against ``reference`` (-, a fraction, not %).

    Parameters
    ----------
    reference, measured
        Signals, shape (n,).
    normalise
        ``"range"`` (RMS(e)/(max − min) of the reference), ``"rms"`` (RMS(e)/RMS(reference))
        or ``"peak"`` (RMS(e)/max|reference|).
    """
    r, m = _pair(reference, measured)
    e = float(np.sqrt(np.mean((m - r) ** 2)))
    if normalise == "range":
        scale = float(r.max() - r.min())
    elif normalise == "rms":
        scale = float(np.sqrt(np.mean(r**2)))
    elif normalise == "peak":
        scale = float(np.max(np.abs(r)))
    else:
        raise ValueError(f"unknown normalisation {normalise!r}: use 'range', 'rms' or 'peak'")
    if scale == 0.0:
        raise ValueError("reference is identically zero (or flat): cannot normalise")
    return e / scale


def peak_error(reference: ArrayLike, measured: ArrayLike) -> float:
    """Normalised peak error ``max|m − r| / max|r|`` (-), the benchmark's J3."""
    r, m = _pair(reference, measured)
    scale = float(np.max(np.abs(r)))
    if scale == 0.0:
        raise ValueError("reference is identically zero: cannot normalise")
    return float(np.max(np.abs(m - r))) / scale


def peak_value_error(reference: ArrayLike, estimate: ArrayLike) -> float:
    """Relative error of the peak value ``(max|ŷ| − max|y|) / max|y|`` (-), signed.

    The seed paper's "peak acceleration error" of a hybrid run against its reference.
    """
    r, m = _pair(reference, estimate)
    scale = float(np.max(np.abs(r)))
    if scale == 0.0:
        raise ValueError("reference is identically zero: cannot normalise")
    return (float(np.max(np.abs(m))) - scale) / scale


class TrackingMetrics(NamedTuple):
    """Tracking of a reference by a measurement; fractions, not %."""

    delay: float
    """Cross-correlation delay of the measurement behind the reference (s), J1."""
    nrmse: float
    """RMS error / range of the reference (-)."""
    nrmse_rms: float
    """RMS error / RMS of the reference (-), J2."""
    peak_error: float
    """max |error| / max |reference| (-), J3."""


def tracking_metrics(
    reference: ArrayLike, measured: ArrayLike, dt: float, max_lag: float = 0.1
) -> TrackingMetrics:
    """All tracking metrics of ``measured`` against ``reference`` sampled every ``dt`` (s)."""
    return TrackingMetrics(
        cross_correlation_delay(reference, measured, dt, max_lag),
        nrmse(reference, measured, "range"),
        nrmse(reference, measured, "rms"),
        peak_error(reference, measured),
    )


def nstd_error(reference: ArrayLike, measured: ArrayLike) -> float:
    """``std(m − r) / std(r)`` (-): the vRTHS benchmark's normalised RMS error (J2, J4, J6, J7).

    The benchmark's evaluation script takes standard deviations, so a constant offset of the
    error does not count; :func:`nrmse` with ``"rms"`` is the same with the means kept.
    """
    r, m = _pair(reference, measured)
    scale = float(np.std(r))
    if scale == 0.0:
        raise ValueError("reference is flat: cannot normalise")
    return float(np.std(m - r)) / scale


def rms_value_error(reference: ArrayLike, estimate: ArrayLike) -> float:
    """Relative error of the RMS value ``RMS(ŷ)/RMS(y) − 1`` (-), signed: the level of a response
    against its reference's, which a peak hides."""
    r, m = _pair(reference, estimate)
    scale = float(np.sqrt(np.mean(r * r)))
    if scale == 0.0:
        raise ValueError("reference is identically zero: cannot normalise")
    return float(np.sqrt(np.mean(m * m))) / scale - 1.0


BENCHMARK_CRITERIA: dict[str, str] = {
    "J1": "tracking delay of x_m behind the target x_t, by cross-correlation (s)",
    "J2": "tracking error std(x_m − x_t)/std(x_t) (-)",
    "J3": "tracking peak error max|x_m − x_t|/max|x_t| (-)",
    "J4": "interface displacement error std(x_m − u_ss,ref)/std(u_ss,ref) (-)",
    "J5": "interface displacement peak error max|x_m − u_ss,ref|/max|u_ss,ref| (-)",
    "J6": "car-body acceleration error std(a − a_ref)/std(a_ref) (-)",
    "J7": "car-body velocity error std(v − v_ref)/std(v_ref) (-)",
    "J8": "car-body acceleration peak error max|a − a_ref|/max|a_ref| (-)",
    "J9": "car-body velocity peak error max|v − v_ref|/max|v_ref| (-)",
}
"""The vRTHS benchmark's nine criteria (its ``F4_evaluation.m``) on this loop's signals.

The benchmark's J4/J5 judge the measured displacement of the experimental substructure against
the reference structure's at the interface, here x_m against the reference's u_ss; its J6–J9
judge the numerical substructure's other responses (its 2nd and 3rd floors), here the car
body's acceleration and velocity, the responses a train-bridge test is run for."""


def benchmark_criteria(
    x_t: ArrayLike,
    x_m: ArrayLike,
    u_ref: ArrayLike,
    a_body: ArrayLike,
    a_ref: ArrayLike,
    v_body: ArrayLike,
    v_ref: ArrayLike,
    dt: float,
    max_lag: float = 0.1,
) -> dict[str, float]:
    """J1–J9 of :data:`BENCHMARK_CRITERIA`: J1 in s, the others fractions (not %).

    Parameters
    ----------
    x_t, x_m
        The hybrid run's actuator target and measured displacement (m).
    u_ref
        The reference's interface displacement u_ss (m).
    a_body, a_ref, v_body, v_ref
        Car-body acceleration (m/s²) and velocity (m/s) of the hybrid run and the reference.
    dt
        Sample time (s).
    """
    return {
        "J1": cross_correlation_delay(x_t, x_m, dt, max_lag),
        "J2": nstd_error(x_t, x_m),
        "J3": peak_error(x_t, x_m),
        "J4": nstd_error(u_ref, x_m),
        "J5": peak_error(u_ref, x_m),
        "J6": nstd_error(a_ref, a_body),
        "J7": nstd_error(v_ref, v_body),
        "J8": peak_error(a_ref, a_body),
        "J9": peak_error(v_ref, v_body),
    }


def switch_times(signal: ArrayLike, dt: float) -> tuple[FloatArray, NDArray[np.int8]]:
    """Instants a two-level signal crosses the middle of its range, and the direction of each.

    The crossing between samples k and k+1 is placed by linear interpolation (a law deciding at
    the step instants switches at one of them: the time of its first sample at the new level).

    Returns
    -------
    times
        Crossing times (s), t_k = k·dt.
    direction
        +1 rising, −1 falling.
    """
    x = np.asarray(signal, dtype=np.float64).ravel()
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    if x.size < 2 or not np.all(np.isfinite(x)):
        raise ValueError("signal needs at least 2 finite samples")
    lo, hi = float(x.min()), float(x.max())
    if hi == lo:
        return np.zeros(0), np.zeros(0, dtype=np.int8)
    above = x > 0.5 * (lo + hi)
    k = np.flatnonzero(above[1:] != above[:-1])
    mid = 0.5 * (lo + hi)
    x0, x1 = x[k], x[k + 1]
    frac = (mid - x0) / (x1 - x0)
    direction = np.where(above[k + 1], 1, -1).astype(np.int8)
    return (k + frac) * dt, direction


class SwitchTiming(NamedTuple):
    """Timing of a bang-bang law's switches against its reference's; seconds and fractions."""

    n_reference: int
    """Switches of the reference (-)."""
    n_hybrid: int
    """Switches of the hybrid run (-)."""
    matched: float
    """Fraction of the reference's switches with a hybrid switch of the same direction within
    the window (-)."""
    spurious: float
    """Hybrid switches matched to no reference switch, per reference switch (-)."""
    bias: float
    """Mean signed timing error of the matched switches (s); positive: the hybrid switches late."""
    mean_abs: float
    """Mean |timing error| of the matched switches (s)."""
    p95_abs: float
    """95th percentile of |timing error| of the matched switches (s)."""


def switching_timing(
    reference: ArrayLike, hybrid: ArrayLike, dt: float, window: float = 0.02
) -> SwitchTiming:
    """How well a hybrid run's on-off current switches with the reference's.

    Each reference switch (:func:`switch_times`), in time order, is paired with the nearest
    hybrid switch of the same direction not paired yet (one to one); a pair farther apart than
    ``window`` (s) is no match. A bang-bang law's
    response follows its switch instants, so their timing error is its accuracy; J3 of the
    current itself is 100 % at the first switch one step off.
    """
    tr, dr = switch_times(reference, dt)
    th, dh = switch_times(hybrid, dt)
    if tr.size == 0:
        raise ValueError("the reference never switches")
    errs: list[float] = []
    used = np.zeros(th.size, dtype=bool)
    for t, d in zip(tr, dr, strict=True):
        cand = np.flatnonzero((dh == d) & ~used)
        if cand.size == 0:
            continue
        j = cand[int(np.argmin(np.abs(th[cand] - t)))]
        if abs(th[j] - t) <= window:
            errs.append(float(th[j] - t))
            used[j] = True
    e = np.asarray(errs)
    nan = float("nan")
    return SwitchTiming(
        n_reference=int(tr.size),
        n_hybrid=int(th.size),
        matched=e.size / tr.size,
        spurious=float(np.count_nonzero(~used)) / tr.size,
        bias=float(e.mean()) if e.size else nan,
        mean_abs=float(np.abs(e).mean()) if e.size else nan,
        p95_abs=float(np.percentile(np.abs(e), 95)) if e.size else nan,
    )


def rms_by_band(signal: ArrayLike, dt: float, edges_hz: ArrayLike) -> FloatArray:
    """RMS of ``signal`` (its mean removed) in each frequency band [f_i, f_i+1) (Hz).

    From the DFT by Parseval: over bands that cover 0 Hz to Nyquist the squares sum to the
    signal's variance. ``edges_hz`` ascending; the last band includes its upper edge.
    """
    x = np.asarray(signal, dtype=np.float64).ravel()
    edges = np.asarray(edges_hz, dtype=np.float64).ravel()
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    if x.size < 2 or not np.all(np.isfinite(x)):
        raise ValueError("signal needs at least 2 finite samples")
    if edges.size < 2 or np.any(np.diff(edges) <= 0) or edges[0] < 0:
        raise ValueError(f"band edges must ascend from ≥ 0 Hz, got {edges.tolist()}")
    n = x.size
    spec = np.abs(np.fft.rfft(x - x.mean())) ** 2
    spec[1:] *= 2.0  # one-sided: each bin but DC (and Nyquist, below) stands for two
    if n % 2 == 0:
        spec[-1] /= 2.0
    f = np.fft.rfftfreq(n, dt)
    out = np.empty(edges.size - 1)
    for i in range(out.size):
        hi = f <= edges[i + 1] if i == out.size - 1 else f < edges[i + 1]
        out[i] = np.sqrt(spec[(f >= edges[i]) & hi].sum()) / n
    return out


class ReversalShare(NamedTuple):
    """How much of an error lies around the reversals of a velocity; fractions (-)."""

    reversals: int
    """Sign changes of the velocity (-)."""
    time: float
    """Fraction of the samples within the window of a reversal (-)."""
    energy: float
    """Fraction of the error's energy (sum of squares) in those samples (-)."""
    largest: float
    """Fraction of the ``largest`` largest |errors| in those samples (-)."""


def reversal_share(
    error: ArrayLike, velocity: ArrayLike, dt: float, window: float = 0.01, largest: int = 50
) -> ReversalShare:
    """The share of ``error`` within ±``window`` (s) of a sign change of ``velocity``.

    An MR damper's force turns over where its stroke velocity changes sign (the Dahl term
    Fd(I)·z goes from one side to the other within a stroke of about 1/σ): an error made of the
    timing of those turns lies there, ``energy`` well above ``time``; an error spread over the
    run has ``energy`` ≈ ``time``.
    """
    e = np.asarray(error, dtype=np.float64).ravel()
    v = np.asarray(velocity, dtype=np.float64).ravel()
    if e.shape != v.shape or e.size < 2:
        raise ValueError(f"error and velocity need the same ≥ 2 samples, got {e.size}, {v.size}")
    if not (dt > 0 and window >= 0 and largest >= 1):
        raise ValueError(f"dt > 0, window ≥ 0 s and largest ≥ 1, got {dt}, {window}, {largest}")
    pos = v > 0.0  # a velocity at exactly 0 (at rest) counts as not positive
    flips = np.flatnonzero(pos[1:] != pos[:-1])
    w = round(window / dt)
    near = np.zeros(e.size, dtype=bool)
    if flips.size:  # a flip between k and k+1 marks k − w … k + 1 + w
        marks = np.zeros(e.size + 1, dtype=np.int64)
        np.add.at(marks, np.maximum(flips - w, 0), 1)
        np.add.at(marks, np.minimum(flips + 2 + w, e.size), -1)
        near = np.cumsum(marks[:-1]) > 0
    total = float(np.sum(e * e))
    top = np.argsort(-np.abs(e), kind="stable")[: min(largest, e.size)]
    return ReversalShare(
        reversals=int(flips.size),
        time=float(near.mean()),
        energy=float(np.sum(e[near] ** 2) / total) if total > 0 else 0.0,
        largest=float(near[top].mean()),
    )
