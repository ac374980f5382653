"""The ``virtual`` rig backend: the actuator plant model and the Dahl MR damper, in process.

The same numerics as the in-process chain (:mod:`daemon.loop.steps`): the ``[controller.actuator]``
plant ZOH-discretised at dt with its exact piston velocity (the plant's derivative s·G(s)), and
:class:`~daemon.loop.steps.RigStep` — the modified Dahl damper under ``rig.law`` evaluated at the
plant's x_m(k), then the load cell. Driven through the rig interface it gives, step for step, the
values of :func:`daemon.loop.chain.run_chain` (a test holds the two equal), with the interlocks,
the watchdog-free safe stop and the events of every backend.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

import numpy as np

from daemon.loop.steps import RigStep
from daemon.rig.interface import ReturnType, RigBackend, RigCommand
from messages.codes import RigFlags
from substructures.controller.actuator import Actuator
from substructures.controller.lti import LtiStepper, tf
from substructures.rig.dahl import DahlDamper

if TYPE_CHECKING:
    from daemon.config.root import RthsConfig

__all__ = ["VirtualRig", "piston_velocity_stepper"]


def piston_velocity_stepper(actuator: Actuator) -> LtiStepper:
    """A stepper of the actuator's exact velocity: s·G(s) discretised like the plant (m/s)."""
    num, den = actuator.continuous.tf()
    return LtiStepper(tf(np.polymul(num, [1.0, 0.0]), den).sample(actuator.dt))


class VirtualRig(RigBackend):
    """Actuator plant model + modified Dahl damper + load cell behind the rig interface.

    ``rig.law_timing = "same_step"`` (default): the law is evaluated at the plant's x_m(k), as
    in :class:`~daemon.loop.steps.RigStep` (which it uses). ``"causal"``: the current comes from
    :attr:`law` before the step, as with a hardware rig, and the damper is driven with it —
    step for step what the ``udp`` bridge does against ``rths rig-emulator``.
    """

    NAME: ClassVar[str] = "virtual"
    HARDWARE: ClassVar[bool] = False

    def __init__(self, cfg: RthsConfig) -> None:
        super().__init__(cfg)
        self.actuator = Actuator(cfg.controller.actuator, self.dt)
        self._velocity = piston_velocity_stepper(self.actuator)
        self.rig = RigStep(cfg)
        self.damper = DahlDamper(cfg.damper, self.dt)
        cell = cfg.rig.load_cell
        self._noise_rms = cell.noise_rms
        self._full_scale = cell.full_scale_n
        self._q = None if cell.adc_bits is None else 2.0 * cell.full_scale_n / 2.0**cell.adc_bits
        self._seed = cell.seed
        self._normal = np.random.default_rng(self._seed).standard_normal
        self._stepped = False
        self._flags = 0
        self._values: tuple[float, float, float, float, int] = (0.0, 0.0, 0.0, 0.0, 0)

    def on_activate(self) -> ReturnType:
        self.actuator.reset()
        self._velocity.reset()
        self.rig.reset()
        self.damper.reset()
        self._normal = np.random.default_rng(self._seed).standard_normal
        return ReturnType.OK

    def start_safe_stop(self, ramp_s: float | None = None) -> None:
        super().start_safe_stop(ramp_s)
        self.rig.start_safe_stop()

    def _same_step(self, u: float, v_body: float, v_bogie: float) -> float:
        x_m = self.actuator.step(u)
        v_m = self._velocity.step(u)
        g = self.rig.step(x_m, v_m, v_body, v_bogie)
        self._values = (x_m, v_m, g.f_ss, g.current, g.flags)
        self._stepped = True
        return g.current_cmd

    def _current(self, cmd: RigCommand, u: float) -> float:
        if self.law is not None:
            return super()._current(cmd, u)
        # the law needs x_m(k): the plant is strictly proper, so stepping it with u_c(k) gives
        # x_m(k) first, and the damper is stepped at that stroke
        return self._same_step(u, cmd.v_body, cmd.v_bogie)

    def _load_cell(self, f: float) -> tuple[float, int]:
        # the load cell of RigStep: white noise, then quantisation clipped to ±full scale
        flags = 0
        if self._noise_rms > 0.0:
            f += self._noise_rms * self._normal()
        q = self._q
        if q is not None:
            fs = self._full_scale
            f = min(max(round(f / q) * q, -fs), fs)
            if abs(f) >= fs:
                flags |= RigFlags.FORCE_LIMIT
        return f, flags

    def _send(self, step: int, u: float, current: float, safe_stop: bool) -> bool:
        if self.law is not None:  # causal: the damper driven by the current sent
            x_m = self.actuator.step(u)
            v_m = self._velocity.step(u)
            f, flags = self._load_cell(float(self.damper.step(x_m, v_m, current)))
            self._values = (x_m, v_m, f, float(self.damper.current), flags)
        elif not self._stepped:  # a safe-stop step: the damper's law is off (current 0)
            self._same_step(u, 0.0, 0.0)
        return True

    def _receive(self) -> bool:
        st = self.state
        st.x_m, st.v_m, st.force, st.current, self._flags = self._values
        self._stepped = False
        return True

    def _extra_flags(self) -> int:
        return self._flags
