"""The ``virtual`` rig backend: the actuator plant and the Dahl MR damper, simulated in process.

A mock of the lab's rig behind the same interface as the hardware bridges, as ros2_control's mock
components are: the ``[controller.actuator]`` plant ZOH-discretised at dt with its exact piston
velocity, the modified Dahl damper (``[damper]``) on it under ``rig.law``, and the load cell
(``rig.load_cell``) — a :class:`~substructures.rig.simulated.SimulatedRig`. It has the interlocks,
the safe-stop ramp and the events of every backend; what it lacks is a link that can fail.

``rig.law_timing = "same_step"`` (its default): the law sets the current from the step's own
stroke x_m(k), which the plant gives before the damper is stepped (the dataset's convention).
``"causal"``: the current comes from :attr:`~daemon.rig.interface.RigBackend.law` before the
step, as with a hardware rig — step for step what the ``udp`` bridge does against
``rths rig-emulator``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

from daemon.lifecycle import ReturnType
from daemon.rig.interface import RigBackend, RigCommand
from messages.codes import RigFlags
from substructures.rig.simulated import LoadCell, SimulatedRig

if TYPE_CHECKING:
    from daemon.config.root import RthsConfig

__all__ = ["VirtualRig"]


class VirtualRig(RigBackend):
    """Actuator plant model + modified Dahl damper + load cell behind the rig interface.

    Parameters
    ----------
    cfg
        The run configuration.
    reference
        True: the monolithic reference's perfect rig — the actuator is ideal (x_m = u_c, v_m =
        the command's target velocity) and the load cell exact.
    """

    NAME: ClassVar[str] = "virtual"
    HARDWARE: ClassVar[bool] = False

    def __init__(self, cfg: RthsConfig, *, reference: bool = False) -> None:
        super().__init__(cfg)
        law = cfg.rig.law
        # same step: the rig's own law sets the current; causal: the current is given, to a
        # damper at rest with no current, as the emulator's
        own_law = law if self.law is None else None
        self.sim = SimulatedRig(
            cfg.controller.actuator, cfg.damper, self.dt, own_law, ideal_actuator=reference
        )
        self.load_cell = LoadCell(cfg.rig.load_cell, ideal=reference)
        self._passive = law.kind == "passive"
        self._saturates = law.kind == "skyhook" and law.skyhook.mode != "on_off"
        self._i_max = min(cfg.damper.current_max, law.skyhook.current_max)
        self._stepped = False
        self._values: tuple[float, float, float, float, int] = (0.0, 0.0, 0.0, 0.0, 0)

    def on_activate(self) -> ReturnType:
        self.sim.reset()
        self.load_cell.reset()
        return ReturnType.OK

    def _current(self, cmd: RigCommand, u: float) -> float:
        if self.law is not None:
            return super()._current(cmd, u)
        # same step: the plant is strictly proper, so stepping it with u_c(k) gives x_m(k)
        # first, and the law sets the current at that stroke
        sim = self.sim
        x_m, v_m = sim.move(u, cmd.v_t)
        f = sim.force_law(x_m, v_m, cmd.v_body, cmd.v_bogie)
        flags = 0
        if self._saturates and sim.current_command >= self._i_max:
            flags |= RigFlags.CURRENT_SATURATED
        self._measure(x_m, v_m, f, flags)
        self._stepped = True
        return sim.current_command

    def _measure(self, x_m: float, v_m: float, force: float, flags: int) -> None:
        f, at_full_scale = self.load_cell.measure(force)
        if at_full_scale:
            flags |= RigFlags.FORCE_LIMIT
        self._values = (x_m, v_m, f, self.sim.current, flags)

    def _send(self, step: int, u: float, current: float, safe_stop: bool) -> bool:
        if self._stepped:  # the law's step already moved the rig
            return True
        # the current was given (causal law, a safe stop, a trip): the damper driven by it
        sim = self.sim
        x_m, v_m = sim.move(u)
        # a linear damper (same step only) has no current to switch off
        f = sim.force_law(x_m, v_m, 0.0, 0.0) if self._passive else sim.force_at(x_m, v_m, current)
        self._measure(x_m, v_m, f, 0)
        return True

    def _receive(self) -> bool:
        st = self.state
        st.x_m, st.v_m, st.force, st.current, flags = self._values
        self._flags = flags
        self._stepped = False
        return True

    def _extra_flags(self) -> int:
        return self._flags
