"""The front secondary damper of every working condition, stepped together.

A :class:`DamperBank` holds one damper per condition, each following its
:class:`~substructures.params.DamperLaw`: a passive linear damper, the modified Dahl MR damper
at a constant current, or the Dahl damper under a skyhook law. One call advances all of them by
one step of ``dt`` (vectorised across conditions); the dataset generator uses it with B
conditions, the virtual rig with one.

Sign (DESIGN.md): ``F_ss`` is positive when it resists extension of the suspension, so the
passive damper gives ``F_ss = c·u̇_ss`` with the stroke velocity ``u̇_ss = v_body − v_bogie``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from substructures.params import DahlParams, DamperLaw
from substructures.rig.dahl import DahlDamper
from substructures.rig.skyhook import dahl_inverse_current, desired_force

__all__ = ["DamperBank"]


def _scalar(x: ArrayLike) -> float:
    """A Python float from a float, a NumPy scalar or a one-element array."""
    return x if type(x) is float else float(np.asarray(x, dtype=np.float64).reshape(-1)[0])


FloatArray = NDArray[np.float64]


class DamperBank:
    """One front secondary damper per condition, vectorised.

    Parameters
    ----------
    laws
        The damper law of each condition, length B ≥ 1.
    dahl
        MR damper parameters shared by the non-passive laws.
    dt
        Step (s).
    increment
        Hysteresis update rule of the Dahl damper, see :class:`DahlDamper`.

    Attributes
    ----------
    current
        Effective coil current (A) of each damper after the last step, shape (B,); 0 for
        passive dampers.
    current_command
        Current command (A) of the last step, shape (B,).
    z
        Dahl hysteresis state of each damper (-), shape (B,).
    """

    def __init__(
        self,
        laws: Sequence[DamperLaw],
        dahl: DahlParams,
        dt: float,
        increment: Literal["mean_velocity", "stroke"] = "mean_velocity",
    ) -> None:
        if len(laws) < 1:
            raise ValueError("need at least one damper law")
        self.laws = tuple(laws)
        self.dahl = dahl
        self.dt = float(dt)
        n = len(self.laws)
        kinds = np.array([law.kind for law in self.laws])
        self._passive = kinds == "passive"
        self._constant = kinds == "constant_current"
        sky = kinds == "skyhook"
        modes = np.array([law.skyhook.mode for law in self.laws])
        self._on_off = sky & (modes == "on_off")
        self._clipped = sky & (modes == "clipped")
        self._damping = np.array([law.damping for law in self.laws])
        top = dahl.current_max
        self._i_const = np.array([min(law.current, top) for law in self.laws])
        self._i_sky = np.array([min(law.skyhook.current_max, top) for law in self.laws])
        self._c_sky = np.array([law.skyhook.c_sky for law in self.laws])
        self._dahl = DahlDamper(dahl, self.dt, batch=n, increment=increment)
        # one damper (the virtual rig): the same law in floats, a few µs instead of ~100 µs
        self._single = DahlDamper(dahl, self.dt, increment=increment) if n == 1 else None
        # the one damper's law as floats, for force_single
        self._s_i_const = float(self._i_const[0])
        self._s_i_sky = float(self._i_sky[0])
        self._s_on_off = bool(self._on_off[0])
        self._s_clipped = bool(self._clipped[0])
        self.current_single = 0.0
        self.current_command_single = 0.0
        self.reset()

    @property
    def z(self) -> FloatArray:
        """Dahl hysteresis state (-) of each damper, shape (B,) (unused for passive laws)."""
        if self._single is not None:
            return np.array([float(self._single.z)])
        return self._dahl.z.copy()

    @property
    def single_damper(self) -> DahlDamper:
        """The Dahl damper of a bank of one (what :meth:`force_single` steps).

        Raises
        ------
        ValueError
            The bank holds more than one damper.
        """
        if self._single is None:
            raise ValueError("a bank of several dampers has no single damper")
        return self._single

    @property
    def n(self) -> int:
        """Number of dampers B."""
        return len(self.laws)

    def reset(self) -> None:
        """All dampers at rest at mid-stroke; constant-current dampers at their settled current."""
        i0 = np.where(self._constant, self._i_const, 0.0)
        self._dahl.reset(z=0.0, current=i0)
        if self._single is not None:
            self._single.reset(z=0.0, current=float(i0[0]))
        self.current = np.where(self._passive, 0.0, i0)
        self.current_command = self.current.copy()
        self.current_single = self.current_command_single = float(self.current[0])

    def force(
        self,
        u_ss: ArrayLike,
        v_body: ArrayLike,
        v_bogie: ArrayLike,
        stroke_velocity: ArrayLike | None = None,
    ) -> FloatArray:
        """Advance one step of dt and return each damper's force at its end.

        Parameters
        ----------
        u_ss
            Stroke (m), the secondary suspension relative displacement, shape (B,) or scalar.
        v_body
            Car-body velocity at the damper v_c (m/s), the skyhook reference.
        v_bogie
            Front bogie velocity (m/s).
        stroke_velocity
            Damper stroke velocity (m/s); None uses ``v_body − v_bogie`` (a rig driven by a
            measured stroke may pass its own).

        Returns
        -------
        numpy.ndarray
            F_ss (N), shape (B,), positive resisting extension.
        """
        if self._single is not None:
            return self._force_single(u_ss, v_body, v_bogie, stroke_velocity)
        shape = (self.n,)
        u = np.broadcast_to(np.asarray(u_ss, dtype=np.float64), shape)
        vc = np.broadcast_to(np.asarray(v_body, dtype=np.float64), shape)
        vt = np.broadcast_to(np.asarray(v_bogie, dtype=np.float64), shape)
        vr = vc - vt if stroke_velocity is None else np.asarray(stroke_velocity, dtype=np.float64)
        vr = np.broadcast_to(vr, shape)

        cmd = np.where(self._constant, self._i_const, 0.0)
        active = vc * (vc - vt) > 0.0
        cmd = np.where(self._on_off & active, self._i_sky, cmd)
        if self._clipped.any():
            z_next = self._dahl.predict_z(u, vr)
            f_des = desired_force(vc, vt, self._c_sky)
            i_clip = dahl_inverse_current(f_des, u, vr, z_next, self.dahl, self._i_sky)
            cmd = np.where(self._clipped & active, i_clip, cmd)

        f_mr = np.asarray(self._dahl.step(u, vr, cmd))
        self.current_command = np.where(self._passive, 0.0, cmd)
        self.current = np.where(self._passive, 0.0, self._dahl.current)
        return np.where(self._passive, self._damping * vr, f_mr)

    def _force_single(
        self,
        u_ss: ArrayLike,
        v_body: ArrayLike,
        v_bogie: ArrayLike,
        stroke_velocity: ArrayLike | None,
    ) -> FloatArray:
        u, vc, vt = _scalar(u_ss), _scalar(v_body), _scalar(v_bogie)
        vr = vc - vt if stroke_velocity is None else _scalar(stroke_velocity)
        force = self.force_single(u, vc, vt, vr)
        self.current = np.array([self.current_single])
        self.current_command = np.array([self.current_command_single])
        return np.array([force])

    def force_single(self, u: float, vc: float, vt: float, vr: float) -> float:
        """:meth:`force` of a bank of one damper, in floats: F_ss (N).

        ``u`` stroke (m), ``vc`` car-body and ``vt`` bogie velocity, ``vr`` stroke velocity
        (m/s). Sets :attr:`current_single` and :attr:`current_command_single` (A), and leaves
        the array attributes as they were (the loop's rig reads the floats; :meth:`force`
        updates both). The batched law for B = 1 (a test holds the two paths equal).
        """
        d = self._single
        if d is None:
            raise ValueError("force_single needs a bank of one damper")
        u, vc, vt, vr = float(u), float(vc), float(vt), float(vr)  # NumPy scalars too
        law, p = self.laws[0], self.dahl
        if law.kind == "passive":
            d.step(u, vr, 0.0)
            self.current_single = self.current_command_single = 0.0
            return law.damping * vr
        active = vc * (vc - vt) > 0.0
        cmd = self._s_i_const if law.kind == "constant_current" else 0.0
        z = None
        if self._s_on_off and active:
            cmd = self._s_i_sky
        elif self._s_clipped and active:
            z = d._predict_z_scalar(u, vr)  # the step's own z, given to the step below
            gain = p.c0b * vr + p.fdb * z
            if abs(gain) > 1e-12:
                f_zero = p.k0 * u + p.c0a * vr + p.fda * z - p.f0
                i = (law.skyhook.c_sky * vc - f_zero) / gain
                cmd = min(max(i, 0.0), self._s_i_sky)
        force = d._step_scalar(u, vr, cmd, z)
        self.current_single = d.current
        self.current_command_single = d.current_command
        return force
