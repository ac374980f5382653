"""A linear ARX baseline for the numerical substructure, identified by least squares.

The model a user might pick instead of an LSTM: a multi-input multi-output ARX

    y(k) = Σ_{i=1..na} A_i y(k−i) + Σ_{j=0..nb−1} B_j u(k−j) + c,

with u = [F_ss(k−1), r(k)] and y = [u_ss, a_body, v_body, v_bogie] as in the dataset, started
from rest (u and y zero before step 0, as the physics model and the LSTM are). It is fitted by
ridge-regularised linear least squares on the equation error over the training split, and the
orders (na, nb) are chosen among candidates by the *simulation* error on the validation split
(the model is run on its own outputs, as it would be in the loop). Candidates whose
autoregressive part is unstable are rejected.

Features are scaled by their training standard deviation (not shifted, so rest stays zero)
for conditioning; the returned model works in SI units. Like the LSTM it sees the irregularity
as its increment Δr by default (:func:`substructures.features.model_features`): a linear model
must otherwise reproduce a static gain of exactly zero from the rail level to every output,
and any error in it is multiplied by the 0.6 m temperature profile.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
import scipy.linalg
from numpy.lib.stride_tricks import sliding_window_view
from pydantic import Field

from substructures.features import model_features
from substructures.params import Params

__all__ = ["ArxModel", "ArxParams", "ArxSelection", "fit_arx", "identify_arx"]


class ArxParams(Params):
    """Orders and regularisation of the ARX baseline (config ``[lstm.baseline]``)."""

    output_lags: list[Annotated[int, Field(ge=0, le=64)]] = Field(
        default_factory=lambda: [2, 4, 8],
        min_length=1,
        description="candidate autoregressive orders na (steps)",
    )
    input_lags: list[Annotated[int, Field(ge=1, le=2000)]] = Field(
        default_factory=lambda: [40, 160, 320],
        min_length=1,
        description=(
            "candidate input orders nb (steps); at 250 km/h the rear wheelset meets the front "
            "wheelset's irregularity ≈ 144 steps later, so nb ≥ 150 lets the model see it"
        ),
    )
    ridge: Annotated[float, Field(ge=0)] = Field(
        1e-7, description="ridge factor, relative to the mean diagonal of XᵀX (-)"
    )
    row_stride: Annotated[int, Field(ge=1, le=100)] = Field(
        2, description="use every n-th time step as a least-squares row (-)"
    )
    irregularity_input: Literal["increment", "level"] = Field(
        "increment", description="what the model sees of r: r(k) − r(k−1), or r(k)"
    )


@dataclass(frozen=True)
class ArxModel:
    """An identified ARX model (SI units in and out).

    Attributes
    ----------
    na, nb : int
        Output and input orders (steps).
    a : ndarray, shape (n_outputs, na·n_outputs)
        Coefficients on ``[y(k−1), ..., y(k−na)]`` (scaled units).
    b : ndarray, shape (n_outputs, nb·n_inputs)
        Coefficients on ``[u(k), ..., u(k−nb+1)]`` (scaled units).
    c : ndarray, shape (n_outputs,)
        Intercept (scaled units).
    input_scale, output_scale : ndarray
        Training standard deviations (SI units) the coefficients are scaled by.
    """

    na: int
    nb: int
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    input_scale: np.ndarray
    output_scale: np.ndarray
    irregularity_input: str = "increment"

    @property
    def n_inputs(self) -> int:
        return int(self.input_scale.shape[0])

    @property
    def n_outputs(self) -> int:
        return int(self.output_scale.shape[0])

    @property
    def n_parameters(self) -> int:
        return int(self.a.size + self.b.size + self.c.size)

    def spectral_radius(self) -> float:
        """Largest |eigenvalue| of the autoregressive companion matrix (< 1: stable)."""
        m, na = self.n_outputs, self.na
        if na == 0:
            return 0.0
        comp = np.zeros((m * na, m * na))
        comp[:m, :] = self.a
        comp[m:, :-m] = np.eye(m * (na - 1))
        return float(np.max(np.abs(np.linalg.eigvals(comp))))

    def simulate(self, inputs: np.ndarray) -> np.ndarray:
        """Run the model on its own outputs from rest.

        Parameters
        ----------
        inputs : ndarray, shape (n_steps, n_inputs) or (n_samples, n_steps, n_inputs)
            SI units (N, m).

        Returns
        -------
        ndarray, shape (..., n_steps, n_outputs)
            SI units (m, m/s², m/s, m/s).
        """
        u = np.asarray(inputs, dtype=np.float64)
        single = u.ndim == 2
        if single:
            u = u[None]
        u = model_features(u, self.irregularity_input)
        n, t, _ = u.shape
        m = self.n_outputs
        forced = np.stack([_input_regressors(s / self.input_scale, self.nb) @ self.b.T for s in u])
        forced += self.c
        y = np.zeros((n, t, m))
        hist = np.zeros((n, m * self.na))
        a_t = self.a.T
        for k in range(t):
            yk = forced[:, k] + hist @ a_t if self.na else forced[:, k]
            y[:, k] = yk
            if self.na:
                hist[:, m:] = hist[:, :-m]
                hist[:, :m] = yk
        y *= self.output_scale
        return y[0] if single else y


@dataclass(frozen=True)
class ArxSelection:
    """The chosen model and the validation score of every candidate.

    ``candidates`` rows: ``(na, nb, spectral_radius, validation_nmse)``; the score is the mean
    over outputs of the simulation MSE divided by the output variance (inf if unstable).
    """

    model: ArxModel
    candidates: list[tuple[int, int, float, float]]


def _input_regressors(u: np.ndarray, nb: int) -> np.ndarray:
    """Rows ``[u(k), u(k−1), ..., u(k−nb+1)]`` for every k of a (T, n_in) array, zero before 0."""
    t, n_in = u.shape
    padded = np.concatenate([np.zeros((nb - 1, n_in)), u])
    # windows[k] = padded[k : k + nb] = u(k−nb+1 .. k); reverse so lag 0 comes first
    win = sliding_window_view(padded, nb, axis=0)[:, :, ::-1]  # (T, n_in, nb)
    return np.ascontiguousarray(win.transpose(0, 2, 1)).reshape(t, nb * n_in)


def _output_regressors(y: np.ndarray, na: int) -> np.ndarray:
    """Rows ``[y(k−1), ..., y(k−na)]`` for every k, zero before 0."""
    t, m = y.shape
    if na == 0:
        return np.zeros((t, 0))
    padded = np.concatenate([np.zeros((na, m)), y[:-1]])
    win = sliding_window_view(padded, na, axis=0)[:, :, ::-1]  # (T, m, na)
    return np.ascontiguousarray(win.transpose(0, 2, 1)).reshape(t, na * m)


def fit_arx(
    inputs: np.ndarray,
    outputs: np.ndarray,
    na: int,
    nb: int,
    *,
    ridge: float = 1e-7,
    row_stride: int = 1,
    scales: tuple[np.ndarray, np.ndarray] | None = None,
    irregularity_input: str = "increment",
) -> ArxModel:
    """Least-squares ARX of orders (na, nb) on samples (n, T, n_in) → (n, T, n_out), SI units.

    ``scales`` = (input std, output std) to use, of the model's features; by default the std
    over the samples given. ``irregularity_input``: see the module docstring.
    """
    u_all = model_features(np.asarray(inputs, dtype=np.float64), irregularity_input)
    y_all = np.asarray(outputs, dtype=np.float64)
    if u_all.ndim != 3 or y_all.ndim != 3 or u_all.shape[:2] != y_all.shape[:2]:
        raise ValueError("inputs and outputs must be (n_samples, n_steps, features) alike")
    if nb < 1 or na < 0:
        raise ValueError("need nb >= 1 and na >= 0")
    if scales is None:
        su = u_all.reshape(-1, u_all.shape[-1]).std(axis=0)
        sy = y_all.reshape(-1, y_all.shape[-1]).std(axis=0)
        scales = (np.where(su > 0, su, 1.0), np.where(sy > 0, sy, 1.0))
    su, sy = scales
    m = y_all.shape[-1]
    n_reg = na * m + nb * u_all.shape[-1] + 1
    xtx = np.zeros((n_reg, n_reg))
    xty = np.zeros((n_reg, m))
    for u, y in zip(u_all, y_all, strict=True):
        un, yn = u / su, y / sy
        x = np.concatenate(
            [_output_regressors(yn, na), _input_regressors(un, nb), np.ones((len(un), 1))], axis=1
        )[::row_stride]
        target = yn[::row_stride]
        xtx += x.T @ x
        xty += x.T @ target
    lam = ridge * float(np.mean(np.diag(xtx)))
    theta = scipy.linalg.solve(xtx + lam * np.eye(n_reg), xty, assume_a="pos")
    theta = theta.T  # (m, n_reg)
    return ArxModel(
        na=na,
        nb=nb,
        a=theta[:, : na * m].copy(),
        b=theta[:, na * m : -1].copy(),
        c=theta[:, -1].copy(),
        input_scale=np.asarray(su, dtype=np.float64),
        output_scale=np.asarray(sy, dtype=np.float64),
        irregularity_input=irregularity_input,
    )


def identify_arx(
    train_inputs: np.ndarray,
    train_outputs: np.ndarray,
    val_inputs: np.ndarray,
    val_outputs: np.ndarray,
    params: ArxParams | None = None,
) -> ArxSelection:
    """Fit every candidate order on the training split and keep the best by validation.

    Returns
    -------
    ArxSelection
        The model with the lowest validation simulation error among the stable candidates.

    Raises
    ------
    ValueError
        No candidate was stable.
    """
    p = params or ArxParams()
    tu = model_features(np.asarray(train_inputs, dtype=np.float64), p.irregularity_input)
    ty = np.asarray(train_outputs, dtype=np.float64)
    su = tu.reshape(-1, tu.shape[-1]).std(axis=0)
    sy = ty.reshape(-1, ty.shape[-1]).std(axis=0)
    scales = (np.where(su > 0, su, 1.0), np.where(sy > 0, sy, 1.0))
    var = np.asarray(val_outputs).reshape(-1, ty.shape[-1]).var(axis=0)
    var = np.where(var > 0, var, 1.0)
    rows: list[tuple[int, int, float, float]] = []
    best: tuple[float, ArxModel] | None = None
    for na in p.output_lags:
        for nb in p.input_lags:
            model = fit_arx(
                train_inputs,
                ty,
                na,
                nb,
                ridge=p.ridge,
                row_stride=p.row_stride,
                scales=scales,
                irregularity_input=p.irregularity_input,
            )
            rho = model.spectral_radius()
            score = float("inf")
            if rho < 1.0:
                with np.errstate(over="ignore", invalid="ignore"):
                    pred = model.simulate(val_inputs)
                err = ((pred - val_outputs) ** 2).reshape(-1, ty.shape[-1]).mean(axis=0) / var
                if np.isfinite(err).all():
                    score = float(err.mean())
            rows.append((na, nb, rho, score))
            if np.isfinite(score) and (best is None or score < best[0]):
                best = (score, model)
    if best is None:
        raise ValueError("no stable ARX candidate; try smaller output_lags or more ridge")
    return ArxSelection(best[1], rows)
