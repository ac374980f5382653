"""The modified Dahl model of a magnetorheological (MR) damper, with an unconditionally stable step.

Force and hysteresis (Zhou & Qu 2002; domain.md §3), with stroke ``x`` (m) and its velocity
``ẋ`` (m/s):

    F = k0·x + c0(I)·ẋ + Fd(I)·z − f0,      ż = σ·(ẋ − |ẋ|·z),
    c0(I) = c0a + c0b·I,                    Fd(I) = Fda + Fdb·I.

Over a step of ``dt`` with constant ``ẋ`` the hysteresis equation is linear in ``z`` and solved
exactly, ``z ← s + (z − s)·exp(−σ|ẋ|dt)`` with ``s = sgn ẋ``: unconditionally stable and
``|z| ≤ 1`` for any step and velocity once it holds at the start. The constant ``ẋ`` of a step
is the mean of the velocities at its ends (second order; 1e-5 in z at 2 ms and 1 Hz, where the
end velocity alone errs by 3e-2), or the stroke increment over dt (exact for a stroke that is
monotonic within the step, since z depends on the stroke path only). The effective coil current
``I`` follows the command with an optional first-order lag ``dI/dt = −η(I − I_cmd)``, also
updated exactly for a command held over the step; commands are clipped to ``[0, I_max]``.

Sign: ``F`` is positive when it resists extension (``ẋ > 0`` gives ``F > 0`` for a passive
damper), the convention of ``F_ss`` in DESIGN.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from substructures.params import DahlParams

__all__ = [
    "DahlDamper",
    "DahlResponse",
    "current_lag_update",
    "dahl_force",
    "hysteresis_update",
    "simulate_dahl",
]

FloatArray = NDArray[np.float64]


def dahl_force(
    params: DahlParams, x: ArrayLike, xdot: ArrayLike, z: ArrayLike, current: ArrayLike
) -> FloatArray:
    """Damper force F (N) at stroke x (m), velocity xdot (m/s), state z (-), current (A)."""
    i = np.asarray(current, dtype=np.float64)
    return (
        params.k0 * np.asarray(x, dtype=np.float64)
        + (params.c0a + params.c0b * i) * np.asarray(xdot, dtype=np.float64)
        + (params.fda + params.fdb * i) * np.asarray(z, dtype=np.float64)
        - params.f0
    )


def hysteresis_update(z: ArrayLike, xdot: ArrayLike, sigma: float, dt: float) -> FloatArray:
    """Exact solution of ``ż = σ(ẋ − |ẋ|z)`` after ``dt`` (s) at constant xdot (m/s).

    Parameters
    ----------
    z
        Hysteresis state at the start of the step (-), ``|z| ≤ 1``.
    xdot
        Stroke velocity over the step (m/s).
    sigma
        σ (1/m).
    dt
        Step (s), non-negative.

    Returns
    -------
    numpy.ndarray
        z at the end of the step (-); ``|z| ≤ 1`` whenever it held at the start.
    """
    v = np.asarray(xdot, dtype=np.float64)
    s = np.sign(v)
    return s + (np.asarray(z, dtype=np.float64) - s) * np.exp(-sigma * np.abs(v) * dt)


def current_lag_update(
    current: ArrayLike, command: ArrayLike, eta: float | None, dt: float
) -> FloatArray:
    """Exact first-order lag ``dI/dt = −η(I − I_cmd)`` over dt (s); eta None: I = I_cmd at once."""
    cmd = np.asarray(command, dtype=np.float64)
    if eta is None:
        return cmd.copy()
    return cmd + (np.asarray(current, dtype=np.float64) - cmd) * np.exp(-eta * dt)


class DahlDamper:
    """Modified Dahl MR damper stepped at a fixed dt, single or batched.

    Parameters
    ----------
    params
        Damper parameters (SI units, see :class:`~substructures.params.DahlParams`).
    dt
        Step (s).
    batch
        None for one damper (``step`` takes and returns floats), or B for B independent
        dampers (arrays of shape (B,)).
    increment
        The constant velocity the exact hysteresis update assumes over a step:
        ``"mean_velocity"`` (default) the mean of the stroke velocities at the step's two ends,
        second-order accurate; ``"stroke"`` the stroke increment over the step divided by dt,
        exact whenever the stroke is monotonic within the step (z depends on the stroke path
        only, not on its rate).

    Attributes
    ----------
    z
        Hysteresis state (-): a float for one damper, shape (B,) for a batch (as every
        attribute here).
    current
        Effective coil current (A) after the last step.
    current_command
        The last clipped current command (A).
    x, xdot
        Stroke (m) and stroke velocity (m/s) at the end of the last step.
    force_value
        The force (N) of the last step.

    Notes
    -----
    ``step(x, xdot, current_cmd)`` advances the state over the step that ends now: the command
    (clipped to ``[0, I_max]``) is taken as held over that step and drives the current lag,
    ``z`` follows the exact update, and the force is evaluated at the end of the step with the
    stroke ``x`` and velocity ``xdot``. Without a lag (``eta`` None) the command acts at once,
    the limit of ``eta → ∞``.
    """

    def __init__(
        self,
        params: DahlParams,
        dt: float,
        batch: int | None = None,
        increment: Literal["mean_velocity", "stroke"] = "mean_velocity",
    ) -> None:
        if not dt > 0:
            raise ValueError("dt must be positive")
        if batch is not None and batch < 1:
            raise ValueError("batch must be None or at least 1")
        if increment not in ("mean_velocity", "stroke"):
            raise ValueError(f"increment must be 'mean_velocity' or 'stroke', got {increment!r}")
        self.params = params
        self.dt = float(dt)
        self.batch = batch
        self.increment = increment
        self._shape: tuple[int, ...] = () if batch is None else (batch,)
        self._lag = 0.0 if params.eta is None else float(np.exp(-params.eta * self.dt))
        self.reset()

    def reset(
        self,
        z: ArrayLike = 0.0,
        current: ArrayLike = 0.0,
        x: ArrayLike = 0.0,
        xdot: ArrayLike = 0.0,
    ) -> None:
        """Set the state: hysteresis z (-), coil current (A), stroke (m) and velocity (m/s) now.

        The defaults put the damper at rest at mid-stroke with no current.
        """
        z_a = self._array(z)
        if np.any(np.abs(z_a) > 1.0):
            raise ValueError("|z| must not exceed 1")
        current_a = np.clip(self._array(current), 0.0, self.params.current_max)
        x_a, xdot_a = self._array(x), self._array(xdot)
        force = dahl_force(self.params, x_a, xdot_a, z_a, current_a)
        if self.batch is None:  # floats: the scalar step stores floats
            self.z, self.current, self.current_command = (
                float(z_a),
                float(current_a),
                float(current_a),
            )
            self.x, self.xdot, self.force_value = float(x_a), float(xdot_a), float(force)
        else:
            self.z, self.current, self.current_command = z_a, current_a, current_a.copy()
            self.x, self.xdot, self.force_value = x_a, xdot_a, force

    def _array(self, value: ArrayLike) -> FloatArray:
        return np.array(np.broadcast_to(np.asarray(value, dtype=np.float64), self._shape))

    def _step_velocity(self, x: FloatArray, xdot: FloatArray) -> FloatArray:
        if self.increment == "stroke":
            return (x - self.x) / self.dt
        return 0.5 * (self.xdot + xdot)

    def predict_z(self, x: ArrayLike, xdot: ArrayLike) -> FloatArray:
        """The hysteresis state (-) at the end of a step to stroke x (m), velocity xdot (m/s).

        Does not change the damper.
        """
        if self.batch is None:
            return np.array(self._predict_z_scalar(float(x), float(xdot)))
        v = self._step_velocity(self._array(x), self._array(xdot))
        return hysteresis_update(self.z, v, self.params.sigma, self.dt)

    def _predict_z_scalar(self, x: float, xdot: float) -> float:
        v = (x - self.x) / self.dt if self.increment == "stroke" else 0.5 * (self.xdot + xdot)
        s = (v > 0.0) - (v < 0.0)
        return s + (self.z - s) * math.exp(-self.params.sigma * abs(v) * self.dt)

    def step(self, x: ArrayLike, xdot: ArrayLike, current_cmd: ArrayLike) -> FloatArray | float:
        """Advance one step and return the force at its end.

        Parameters
        ----------
        x
            Stroke at the end of the step (m).
        xdot
            Stroke velocity at the end of the step (m/s).
        current_cmd
            Coil current command (A), clipped to ``[0, I_max]``.

        Returns
        -------
        float or numpy.ndarray
            Force F (N), positive resisting extension; a float for a single damper.
        """
        if self.batch is None:
            return self._step_scalar(float(x), float(xdot), float(current_cmd))
        p = self.params
        cmd = np.clip(self._array(current_cmd), 0.0, p.current_max)
        self.current = cmd + (self.current - cmd) * self._lag
        self.current_command = cmd
        x_a, v_a = self._array(x), self._array(xdot)
        self.z = hysteresis_update(self.z, self._step_velocity(x_a, v_a), p.sigma, self.dt)
        self.x, self.xdot = x_a, v_a
        self.force_value = dahl_force(p, x_a, v_a, self.z, self.current)
        return self.force_value.copy()

    def _step_scalar(
        self, x: float, xdot: float, current_cmd: float, z: float | None = None
    ) -> float:
        # The same step as the batched path, in floats: a few µs instead of tens per call.
        # z: the end-of-step hysteresis state if the caller has predicted it (the same value)
        p = self.params
        cmd = min(max(current_cmd, 0.0), p.current_max)
        current = cmd + (self.current - cmd) * self._lag
        if z is None:
            z = self._predict_z_scalar(x, xdot)
        force = p.k0 * x + (p.c0a + p.c0b * current) * xdot + (p.fda + p.fdb * current) * z - p.f0
        self.current = current
        self.current_command = cmd
        self.z = z
        self.x = x
        self.xdot = xdot
        self.force_value = force
        return force


@dataclass(frozen=True)
class DahlResponse:
    """A damper simulation: time (s), force (N), hysteresis state z (-), current (A)."""

    time: FloatArray
    force: FloatArray
    z: FloatArray
    current: FloatArray


def simulate_dahl(
    params: DahlParams,
    dt: float,
    x: ArrayLike,
    xdot: ArrayLike,
    current_cmd: ArrayLike,
    *,
    z0: float = 0.0,
    current0: float | None = None,
    x0: float = 0.0,
    xdot0: float = 0.0,
    increment: Literal["mean_velocity", "stroke"] = "mean_velocity",
) -> DahlResponse:
    """Drive one damper through a stroke history sampled every dt.

    Parameters
    ----------
    params
        Damper parameters.
    dt
        Sample step (s).
    x, xdot
        Stroke (m) and stroke velocity (m/s) at the end of each step, shape (n,).
    current_cmd
        Current command (A) per step, shape (n,) or scalar.
    z0
        Initial hysteresis state (-).
    current0
        Initial coil current (A); None starts at the first command (settled).
    x0, xdot0
        Stroke (m) and velocity (m/s) at time 0.
    increment
        Hysteresis update rule, see :class:`DahlDamper`.

    Returns
    -------
    DahlResponse
        Sample k holds the state at the end of step k, at time (k+1)·dt.
    """
    x = np.asarray(x, dtype=np.float64)
    xdot = np.asarray(xdot, dtype=np.float64)
    if x.ndim != 1 or xdot.shape != x.shape:
        raise ValueError("x and xdot must be one-dimensional of one length")
    cmd = np.broadcast_to(np.asarray(current_cmd, dtype=np.float64), x.shape)
    damper = DahlDamper(params, dt, increment=increment)
    i0 = (cmd[0] if x.size else 0.0) if current0 is None else current0
    damper.reset(z0, i0, x0, xdot0)
    n = x.size
    force, z, cur = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        force[k] = damper.step(x[k], xdot[k], cmd[k])
        z[k] = damper.z
        cur[k] = damper.current
    return DahlResponse(time=(np.arange(n) + 1) * dt, force=force, z=z, current=cur)
