"""The rig in simulation: a servo-hydraulic actuator driving the MR damper, and a load cell.

What a lab's rig is, as numerics with no I/O: the actuator plant
(:class:`~substructures.controller.actuator.Actuator`, ZOH-exact at the step instants) with the
piston's velocity (the plant's derivative s·G(s), discretised the same way), the modified Dahl
damper mounted on the piston, and the load cell that measures the damper's force. The
``virtual`` rig backend and ``rths rig-emulator`` both step a :class:`SimulatedRig`; the
controller only ever sees what the rig measures.

Per step k, the command u_c(k) held over the step:

1. :meth:`SimulatedRig.move` gives the piston's x_m(k) and v_m(k) (the plant is strictly proper:
   x_m(k) depends on the commands up to k−1, so it can be read in the same tick the command of
   step k is written, as with hardware);
2. the damper's force at that stroke, its coil current either set by the semi-active law on the
   step's own stroke (:meth:`SimulatedRig.force_law`, the dataset's convention) or given
   (:meth:`SimulatedRig.force_at`: a law run before the step, or the current a command carries);
3. :meth:`LoadCell.measure`: white noise, then quantisation clipped to ± full scale.
"""

from __future__ import annotations

import numpy as np

from substructures.controller.actuator import Actuator
from substructures.controller.lti import LtiStepper, tf
from substructures.params import ActuatorParams, DahlParams, DamperLaw, LoadCellParams
from substructures.rig.dahl import DahlDamper
from substructures.rig.damper_laws import DamperBank

__all__ = ["LoadCell", "SimulatedRig", "piston_velocity"]


def piston_velocity(actuator: Actuator) -> LtiStepper:
    """A stepper of the exact piston velocity (m/s): s·G(s) discretised like the plant."""
    num, den = actuator.continuous.tf()
    return LtiStepper(tf(np.polymul(num, [1.0, 0.0]), den).sample(actuator.dt))


class LoadCell:
    """The force measurement between the damper and the loop: noise and quantisation.

    Parameters
    ----------
    params
        Noise (rms or SNR), full scale, ADC bits and the noise seed.
    ideal
        True: the measurement is the force itself (the monolithic reference).
    """

    __slots__ = ("_normal", "full_scale", "noise_rms", "q_step", "seed")

    def __init__(self, params: LoadCellParams, *, ideal: bool = False) -> None:
        self.noise_rms = 0.0 if ideal else params.noise_rms
        """Noise (N rms)."""
        self.full_scale = float(params.full_scale_n)
        """Range ± full scale (N)."""
        bits = params.adc_bits
        self.q_step = None if ideal or bits is None else 2.0 * params.full_scale_n / 2.0**bits
        """Quantisation step (N), or None."""
        self.seed = params.seed
        self.reset()

    def reset(self) -> None:
        """Back to the start of the noise sequence."""
        self._normal = np.random.default_rng(self.seed).standard_normal

    def measure(self, force: float) -> tuple[float, bool]:
        """The measured force (N) of ``force`` (N), and whether it sits at ± full scale."""
        f = force
        if self.noise_rms > 0.0:
            f += self.noise_rms * self._normal()
        q = self.q_step
        if q is None:
            return f, False
        fs = self.full_scale
        f = min(max(round(f / q) * q, -fs), fs)
        return f, abs(f) >= fs


class SimulatedRig:
    """The actuator plant and the MR damper on it, one step per call.

    Parameters
    ----------
    actuator
        The servo-hydraulic actuator's plant.
    damper
        The modified Dahl MR damper.
    dt
        Step (s).
    law
        The damper's semi-active law, for :meth:`force_law`; None: the current is always given
        (:meth:`force_at`).
    ideal_actuator
        True: a perfect actuator, x_m = u_c and v_m = the velocity given with the command (the
        monolithic reference's rig).
    """

    def __init__(
        self,
        actuator: ActuatorParams,
        damper: DahlParams,
        dt: float,
        law: DamperLaw | None = None,
        *,
        ideal_actuator: bool = False,
    ) -> None:
        self.dt = float(dt)
        self.ideal_actuator = ideal_actuator
        self.actuator = Actuator(actuator, self.dt)
        self._velocity = piston_velocity(self.actuator)
        self.law = law
        self.bank = None if law is None else DamperBank([law], damper, self.dt)
        self.damper: DahlDamper = (
            DahlDamper(damper, self.dt) if self.bank is None else self.bank.single_damper
        )
        """The damper (the law's own when there is a law)."""
        self.current_command = 0.0
        """Coil current commanded for the last step (A)."""
        self.current = 0.0
        """Coil current in effect after the last step (A)."""
        self.reset()

    def reset(self) -> None:
        """At rest in neutral: plant, piston velocity and damper."""
        self.actuator.reset()
        self._velocity.reset()
        if self.bank is not None:
            self.bank.reset()
            self.current = self.current_command = self.bank.current_single
        else:
            self.damper.reset()
            self.current = self.current_command = float(self.damper.current)

    def move(self, u_c: float, v_c: float = 0.0) -> tuple[float, float]:
        """The piston's (x_m (m), v_m (m/s)) at the end of the step commanded ``u_c`` (m).

        ``v_c`` (m/s) is the commanded velocity, used only by the ideal actuator.
        """
        if self.ideal_actuator:
            return u_c, v_c
        return self.actuator.step(u_c), self._velocity.step(u_c)

    def force_law(self, x_m: float, v_m: float, v_body: float, v_bogie: float) -> float:
        """F (N) at stroke ``x_m`` (m), velocity ``v_m`` (m/s), the law setting the current.

        The law sees the step's own stroke and the car-body and bogie velocities (m/s).
        """
        bank = self.bank
        if bank is None:
            raise ValueError("this rig has no semi-active law: give the current (force_at)")
        f = bank.force_single(x_m, v_body, v_bogie, v_m)
        self.current_command = bank.current_command_single
        self.current = bank.current_single
        return f

    def force_at(self, x_m: float, v_m: float, current: float) -> float:
        """F (N) at stroke ``x_m`` (m), velocity ``v_m`` (m/s), coil current command (A)."""
        f = float(self.damper.step(x_m, v_m, current))
        self.current_command = current
        self.current = float(self.damper.current)
        return f
