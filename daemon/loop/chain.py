"""The loop's three steps strung together in one process: a run's offline twin, and its reference.

:func:`run_chain` executes exactly the per-step numerics the three node processes run
(:mod:`daemon.loop.steps`), in the same order, without transport or clock. With ``f_applied``
(the forces the supervisor actually handed to each numerical step, as recorded in the MCAP log)
it reproduces a live run bit for bit, misses and holds included. With ``reference=True`` it is
the monolithic simulation of the same condition: the physics model with the Dahl damper inside,
no actuator, no delay, no load-cell noise (the rig sees x_m = u_ss, v_m = v_body − v_bogie).

:func:`accuracy` compares a hybrid result with its reference (issue 4, "What it must show").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from daemon.loop.steps import ControllerStep, NumericalStep, RigStep, numerical_backend
from substructures.controller.metrics import (
    cross_correlation_delay,
    nrmse,
    peak_error,
    peak_value_error,
)

if TYPE_CHECKING:
    from daemon.config.root import RthsConfig
    from daemon.loop.steps import LstmBackend, PhysicsBackend

__all__ = ["ChainResult", "accuracy", "run_chain"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ChainResult:
    """One run of the chain, arrays over the steps k = 0 … n−1 (SI units).

    Attributes
    ----------
    time
        t_k = k·dt (s).
    f_applied
        Force the numerical step k integrated with, F_ss(k−1) (or the held one) (N).
    outputs
        y(k) = [u_ss (m), a_body (m/s²), v_body (m/s), v_bogie (m/s)], (n, 4).
    r
        Irregularity under the front wheelset (m).
    controller
        [x_t (m), v_t (m/s), u_c (m), x_m (m), v_m (m/s), a0 (-), a1 (s), a2 (s²)], (n, 8).
    rig
        [f_ss (N), current_cmd (A), current (A), stroke (m), stroke_velocity (m/s), flags],
        (n, 6).
    """

    time: FloatArray
    f_applied: FloatArray
    outputs: FloatArray
    r: FloatArray
    controller: FloatArray
    rig: FloatArray

    @property
    def u_ss(self) -> FloatArray:
        return self.outputs[:, 0]

    @property
    def a_body(self) -> FloatArray:
        return self.outputs[:, 1]

    @property
    def v_body(self) -> FloatArray:
        return self.outputs[:, 2]

    @property
    def x_m(self) -> FloatArray:
        return self.controller[:, 3]

    @property
    def f_ss(self) -> FloatArray:
        return self.rig[:, 0]


def run_chain(
    cfg: RthsConfig,
    n_steps: int,
    *,
    reference: bool = False,
    f_applied: ArrayLike | None = None,
    backend: PhysicsBackend | LstmBackend | None = None,
) -> ChainResult:
    """Run numerical → controller → rig for ``n_steps`` steps in this process.

    Parameters
    ----------
    cfg
        The configuration the nodes would run.
    n_steps
        Steps (-), at most the route's.
    reference
        The monolithic reference: no actuator or compensation, no load-cell noise.
    f_applied
        Force to hand numerical step k (N), shape (n_steps,): replays a live run's decisions
        (held forces after misses). None: F_ss(k−1) of the chain itself, F_ss(−1) = 0.
    backend
        A numerical backend already built (reset here); built from ``cfg`` if None.
    """
    be = numerical_backend(cfg) if backend is None else backend
    num = NumericalStep(be)
    if not 1 <= n_steps <= num.n_steps:
        raise ValueError(f"n_steps must be in 1..{num.n_steps}, got {n_steps}")
    fa = None if f_applied is None else np.asarray(f_applied, dtype=np.float64).ravel()
    if fa is not None and fa.size < n_steps:
        raise ValueError(f"f_applied has {fa.size} values for {n_steps} steps")
    num.reset()
    ctl = ControllerStep(cfg, reference=reference)
    rig = RigStep(cfg, reference=reference)
    out_f = np.empty(n_steps)
    out_y = np.empty((n_steps, 4))
    out_r = np.empty(n_steps)
    out_c = np.empty((n_steps, 8))
    out_g = np.empty((n_steps, 6))
    f = 0.0
    for k in range(n_steps):
        if fa is not None:
            f = float(fa[k])
        u, a, vb, vg, r = num.step(k, f)
        c = ctl.step(u, vb, vg)
        g = rig.step(c.x_m, c.v_m, vb, vg)
        out_f[k] = f
        out_y[k] = (u, a, vb, vg)
        out_r[k] = r
        out_c[k] = c
        out_g[k] = g
        f = g.f_ss
    return ChainResult(np.arange(n_steps) * num.dt, out_f, out_y, out_r, out_c, out_g)


def accuracy(hybrid: ChainResult, ref: ChainResult, dt: float) -> dict[str, Any]:
    """Accuracy of a hybrid run against its monolithic reference, and the actuator tracking.

    Returns fractions (not %):

    - ``peak_value_error``: ``(max|ŷ| − max|y|)/max|y|`` per output (the seed's "peak
      acceleration error"), for ``a_body``, ``u_ss`` and ``v_body``;
    - ``peak_error``: ``max|ŷ − y| / max|y|`` per output (the benchmark's J3, stricter);
    - ``tracking``: x_m against u_ss of the same run: cross-correlation delay (s), NRMSE over
      the range of u_ss.
    """
    n = min(hybrid.outputs.shape[0], ref.outputs.shape[0])
    names = {"u_ss": 0, "a_body": 1, "v_body": 2}
    pve = {k: peak_value_error(ref.outputs[:n, i], hybrid.outputs[:n, i]) for k, i in names.items()}
    pe = {k: peak_error(ref.outputs[:n, i], hybrid.outputs[:n, i]) for k, i in names.items()}
    target = hybrid.u_ss[:n]
    x_m = hybrid.x_m[:n]
    return {
        "steps": n,
        "peak_value_error": pve,
        "peak_error": pe,
        "tracking": {
            "delay_s": cross_correlation_delay(target, x_m, dt),
            "nrmse": nrmse(target, x_m),
        },
        "ats": {
            "a0": float(hybrid.controller[n - 1, 5]),
            "a1": float(hybrid.controller[n - 1, 6]),
            "a2": float(hybrid.controller[n - 1, 7]),
        },
    }
