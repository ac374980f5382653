"""The LSTM substructure's linear path: a modal state-space filter bank and a route template.

Why. The train–bridge response is linear in the inputs to 1e-5 (superposition, measured on the
physics model) and nearly time-invariant, with memories of seconds (the secondary suspension
without its front damper rings for > 2 s), plus the bridge's response to the car's own weight,
which is the same function of the step index in every test (the car crosses at one speed). A
stacked LSTM fits both only roughly; a linear state-space model identified by least squares
fits them to the last per mille, and the LSTM then learns what is left (the time variance of
the coupling, the Hertz contact, the start-up). Both run in O(1) per step.

Model. With the network's raw features x(k) (SI units: F_ss(k−1), Δr(k), Δr(k−d)…; not the
step index), for each pole p_j of a fixed grid and each feature i the state
``s_ji(k) = p_j s_ji(k−1) + x_i(k)`` (zero before the start), and

    y_lin(k) = W_0ᵀ x(k) + Σ_j (W_jᴿᵀ Re s_j(k) + W_jᴵᵀ Im s_j(k)) + b(min(k, T−1)),

where b is the route template: the per-step mean of the outputs over the training samples less
that of the fitted filter, i.e. a time fixed effect. The poles are a log-spaced grid of
frequencies and damping ratios covering the car's and the bridge's modes (an orthonormal-basis
style model, so the fit is one linear least-squares problem and its simulation error is its
fit error: no output feedback, nothing to go unstable). W and b come from
:func:`fit_linear_path` on the training split only.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from substructures.lstm.kernels import linear_path_step

__all__ = [
    "LINEAR_TENSORS",
    "LinearPath",
    "LinearPathStepper",
    "default_poles",
    "fit_linear_path",
]

LINEAR_TENSORS: tuple[str, ...] = ("linear.poles", "linear.weight", "linear.template")
"""Tensor names of the linear path in a model's weights (float64)."""

DEFAULT_FREQUENCIES_HZ: tuple[float, float, int] = (0.1, 30.0, 16)
"""Pole grid: lowest and highest frequency (Hz) and how many, log-spaced."""
DEFAULT_DAMPING: tuple[float, ...] = (0.05, 0.2, 0.6)
"""Pole grid: damping ratios (-) at each frequency."""


def default_poles(
    dt: float,
    frequencies_hz: tuple[float, float, int] = DEFAULT_FREQUENCIES_HZ,
    damping: Sequence[float] = DEFAULT_DAMPING,
) -> np.ndarray:
    """The discrete poles ``exp((−ζω ± iω√(1−ζ²))·dt)`` of the grid (one of each pair), complex.

    Parameters
    ----------
    dt : float
        Step (s).
    frequencies_hz : (f_min, f_max, n)
        Log-spaced undamped frequencies (Hz), ``0 < f_min < f_max`` below Nyquist.
    damping : sequence of float
        Damping ratios in (0, 1).
    """
    f_min, f_max, n = frequencies_hz
    if dt <= 0:
        raise ValueError("dt must be positive")
    if not 0 < f_min < f_max < 0.5 / dt or n < 1:
        raise ValueError("need 0 < f_min < f_max < Nyquist and at least one frequency")
    if not damping or any(not 0 < z < 1 for z in damping):
        raise ValueError("damping ratios must lie in (0, 1)")
    out = []
    for f in np.geomspace(f_min, f_max, int(n)):
        w = 2 * np.pi * f
        for z in damping:
            out.append(np.exp((-z * w + 1j * w * np.sqrt(1 - z * z)) * dt))
    return np.asarray(out, dtype=np.complex128)


def _states(poles: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Filter states s_j(k) for every pole, (..., T, P, n_in) complex, from x (..., T, n_in)."""
    from scipy.signal import lfilter  # here: the loop's numerical node never filters offline

    out = np.empty((*x.shape[:-1], len(poles), x.shape[-1]), dtype=np.complex128)
    xc = x.astype(np.complex128)
    for j, p in enumerate(poles):
        out[..., j, :] = lfilter([1.0], [1.0, -p], xc, axis=-2)
    return out


def _regressors(poles: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``[x, Re s, Im s]`` per step, (..., T, n_in·(1 + 2P)), the layout of the weight rows."""
    s = _states(poles, x)
    flat = s.reshape(*s.shape[:-2], -1)
    return np.concatenate([x, flat.real, flat.imag], axis=-1)


@dataclass(frozen=True)
class LinearPath:
    """A fitted linear path (see the module docstring); SI units in and out.

    Attributes
    ----------
    poles : ndarray, shape (P,)
        Discrete poles, complex, |p| < 1.
    weight : ndarray, shape (n_in·(1 + 2P), n_out)
        Output weights on ``[x, Re s, Im s]``.
    template : ndarray, shape (T, n_out)
        Route template b(k); steps past its end take its last row.
    """

    poles: np.ndarray
    weight: np.ndarray
    template: np.ndarray

    def __post_init__(self) -> None:
        poles = np.asarray(self.poles, dtype=np.complex128).reshape(-1)
        weight = np.asarray(self.weight, dtype=np.float64)
        template = np.asarray(self.template, dtype=np.float64)
        if poles.size == 0 or np.any(np.abs(poles) >= 1.0):
            raise ValueError("the linear path needs poles inside the unit circle")
        if weight.ndim != 2 or template.ndim != 2 or template.shape[0] < 1:
            raise ValueError("weight must be (rows, n_out) and template (T, n_out)")
        if weight.shape[0] % (1 + 2 * poles.size) or weight.shape[1] != template.shape[1]:
            raise ValueError(
                f"weight {weight.shape} does not fit {poles.size} poles and template "
                f"{template.shape}"
            )
        if not (np.isfinite(weight).all() and np.isfinite(template).all()):
            raise ValueError("the linear path holds NaN or inf")
        object.__setattr__(self, "poles", poles)
        object.__setattr__(self, "weight", weight)
        object.__setattr__(self, "template", template)

    @property
    def n_inputs(self) -> int:
        return self.weight.shape[0] // (1 + 2 * self.poles.size)

    @property
    def n_outputs(self) -> int:
        return self.weight.shape[1]

    def simulate(self, features: np.ndarray) -> np.ndarray:
        """y_lin over whole sequences from the start, features (..., T, n_in) → (..., T, n_out)."""
        x = np.asarray(features, dtype=np.float64)
        if x.shape[-1] != self.n_inputs:
            raise ValueError(f"the linear path takes {self.n_inputs} features, got {x.shape[-1]}")
        if x.ndim > 2:  # one sequence at a time: the regressors of one are ~30 MB per 8000 steps
            return np.stack([self.simulate(xi) for xi in x])
        y = _regressors(self.poles, x) @ self.weight
        t = x.shape[-2]
        idx = np.minimum(np.arange(t), self.template.shape[0] - 1)
        return y + self.template[idx]

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The tensors :data:`LINEAR_TENSORS` (poles as (P, 2) [Re, Im]), float64."""
        return {
            "linear.poles": np.stack([self.poles.real, self.poles.imag], axis=1),
            "linear.weight": self.weight.copy(),
            "linear.template": self.template.copy(),
        }

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray]) -> LinearPath:
        """Inverse of :meth:`to_arrays`; raises ``ValueError`` if a tensor is missing or bad."""
        missing = [k for k in LINEAR_TENSORS if k not in arrays]
        if missing:
            raise ValueError(f"the linear path lacks the tensor(s) {missing}")
        p = np.asarray(arrays["linear.poles"], dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 2:
            raise ValueError(f"linear.poles must be (P, 2), got {p.shape}")
        return cls(p[:, 0] + 1j * p[:, 1], arrays["linear.weight"], arrays["linear.template"])


def fit_linear_path(
    features: np.ndarray,
    outputs: np.ndarray,
    poles: np.ndarray,
    ridge: float = 1e-9,
) -> LinearPath:
    """Least-squares fit of the weights and the route template on training sequences.

    Parameters
    ----------
    features : ndarray, shape (N, T, n_in)
        Raw features (SI), every sample the same length T.
    outputs : ndarray, shape (N, T, n_out)
        Outputs (SI).
    poles : ndarray, shape (P,)
        The pole grid (:func:`default_poles`).
    ridge : float
        Ridge factor, relative to the mean diagonal of the (column-scaled) normal matrix.

    Notes
    -----
    The template is a per-step fixed effect: the weights are fitted on regressors and outputs
    with their per-step mean over the samples removed, then b(k) = ȳ(k) − φ̄(k)ᵀW. The normal
    equations are accumulated sample by sample (memory: one sample's regressors).
    """
    x = np.asarray(features, dtype=np.float64)
    y = np.asarray(outputs, dtype=np.float64)
    if x.ndim != 3 or y.ndim != 3 or x.shape[:2] != y.shape[:2] or x.shape[0] < 1:
        raise ValueError(f"features {x.shape} and outputs {y.shape} must be (N, T, ·) alike")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("the training features or outputs hold NaN or inf")
    poles = np.asarray(poles, dtype=np.complex128)
    n = x.shape[0]
    phi_mean = sum(_regressors(poles, x[i]) for i in range(n)) / n
    y_mean = y.mean(axis=0)
    m = phi_mean.shape[1]
    a = np.zeros((m, m))
    b = np.zeros((m, y.shape[2]))
    for i in range(n):
        phi = _regressors(poles, x[i]) - phi_mean
        a += phi.T @ phi
        b += phi.T @ (y[i] - y_mean)
    scale = np.sqrt(np.diag(a))
    scale[scale == 0] = 1.0
    a_s = a / np.outer(scale, scale)
    lam = ridge * float(np.trace(a_s)) / m
    w = np.linalg.solve(a_s + lam * np.eye(m), b / scale[:, None]) / scale[:, None]
    template = y_mean - phi_mean @ w
    return LinearPath(poles, w, template)


class LinearPathStepper:
    """The linear path one step at a time, allocation-free, on a caller's feature buffer.

    The step is the compiled kernel :func:`~substructures.lstm.kernels.linear_path_step`;
    the stepper holds its arrays (the stateful predictor's kernel calls the same kernel with
    them).

    Parameters
    ----------
    path : LinearPath
        The fitted path.
    x : ndarray, float64, shape (path.n_inputs,)
        The raw features of the current step; the caller writes it before each :meth:`step`.
    """

    def __init__(self, path: LinearPath, x: np.ndarray) -> None:
        if x.shape != (path.n_inputs,) or x.dtype != np.float64:
            raise ValueError(f"feature buffer must be float64, shape ({path.n_inputs},)")
        self.x = x
        self.poles = np.ascontiguousarray(np.stack([path.poles.real, path.poles.imag], axis=1))
        """(P, 2): [Re p, Im p]."""
        self.weight = np.ascontiguousarray(path.weight)
        self.template = np.ascontiguousarray(path.template)
        self.phi = np.zeros(path.weight.shape[0])
        """The regressors ``[x, Re s, Im s]`` of the last step."""
        self.row = np.zeros(1, dtype=np.int64)
        """The template row of the next step."""
        self.y = np.zeros(path.n_outputs)
        self.reset()

    def reset(self) -> None:
        """Zero the filter states: the start of a new test."""
        self.phi.fill(0.0)
        self.row[0] = 0

    def step(self) -> np.ndarray:
        """y_lin(k) for the features now in the buffer (own buffer, overwritten next call)."""
        linear_path_step(self.x, self.poles, self.weight, self.template, self.phi, self.row, self.y)
        return self.y
