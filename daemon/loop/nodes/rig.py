"""The rig node: the MR damper's force F_ss(k) at the actuator's motion, per ControllerOutput(k)."""

from __future__ import annotations

import json
import logging
import time
from typing import TYPE_CHECKING, Any

from daemon.loop.node import LoopNode, ReturnType, StepFaultError, check_finite
from daemon.loop.steps import RigStep, RigValues
from daemon.rig.interface import ReturnType as BridgeResult
from daemon.rig.interface import RigBackend, RigCommand
from daemon.rig.registry import BACKENDS, create_backend
from messages.codes import Reason, Severity
from messages.definitions import ControllerOutput, Message, RigOutput
from messages.keys import Keys

if TYPE_CHECKING:
    from daemon.config.root import RthsConfig

__all__ = ["RigNode"]

log = logging.getLogger("rths.rig")


def _out(g: RigValues, us: float) -> RigOutput:
    return RigOutput(g.f_ss, g.current_cmd, g.current, g.stroke, g.stroke_velocity, us, g.flags)


class RigNode(LoopNode):
    """The rig: virtual (``rig.backend = "virtual"``: Dahl damper, semi-active law, load cell at
    the controller's plant position) or a hardware bridge (``udp``, ``openfresco``:
    :mod:`daemon.rig`), which sends u_c to the real actuator and answers its measured x_m and
    force; an interlock or watchdog trip of the bridge is a fault with its reason."""

    NAME = "rig"
    INPUT = ControllerOutput

    def __init__(self, cfg: RthsConfig) -> None:
        super().__init__(cfg)
        self.numerics: RigStep | None = None
        self.bridge: RigBackend | None = None
        self.hardware = BACKENDS[cfg.rig.backend].hardware
        if self.hardware:  # the bridge ramps the real actuator on its own clock in a safe stop
            self.STOP_CLOCKED = True  # type: ignore[misc]
        self._cmd = RigCommand()
        self._stop_asked = False

    def input_key(self, keys: Keys) -> str:
        return keys.controller_out

    def on_configure(self) -> None:
        if not self.hardware:
            self.numerics = RigStep(self.cfg)
            return
        self.bridge = create_backend(self.cfg)
        if self.bridge.configure() is not BridgeResult.OK:
            raise RuntimeError(f"rig backend {self.cfg.rig.backend}: {self.bridge.error_message}")

    def on_activate(self) -> None:
        if self.bridge is not None:
            if self.bridge.activate() is not BridgeResult.OK:
                raise RuntimeError(f"rig backend: {self.bridge.error_message}")
            return
        assert self.numerics is not None
        self.numerics.reset()

    def _force(self, msg: Message, t_in_ns: int) -> RigOutput:
        rig = self.numerics
        assert rig is not None
        m: ControllerOutput = msg  # type: ignore[assignment]
        g = rig.step(m.x_m, m.v_m, m.v_body, m.v_bogie)
        check_finite(g[:5], "the rig")
        return _out(g, (time.monotonic_ns() - t_in_ns) / 1e3)

    def _exchange(self, k: int, msg: ControllerOutput | None, t_in_ns: int) -> RigOutput:
        """One step of the hardware bridge; a trip outside a safe stop raises its fault."""
        bridge = self.bridge
        assert bridge is not None
        cmd = self._cmd
        cmd.step = k
        if msg is not None:
            cmd.u_c, cmd.x_t, cmd.v_t = msg.u_c, msg.x_t, msg.v_t
            cmd.v_body, cmd.v_bogie = msg.v_body, msg.v_bogie
        rv = bridge.exchange(cmd)
        trip = None
        for ev in bridge.drain_events():
            log.warning("step %d: %s %s: %s", ev.step, ev.severity.name, ev.reason.name, ev.message)
            if trip is None and ev.severity in (Severity.INTERLOCK, Severity.FAULT):
                trip = ev
        if not self._stop_asked:
            if rv is BridgeResult.ERROR:
                raise StepFaultError(Reason.HARDWARE_ERROR, f"rig bridge: {bridge.error_message}")
            if trip is not None:
                raise StepFaultError(trip.reason, trip.message, trip.value)
        st = bridge.state
        us = (time.monotonic_ns() - t_in_ns) / 1e3
        return RigOutput(st.force, st.current_cmd, st.current, st.x_m, st.v_m, us, st.flags)

    def step(self, k: int, msg: Message, t_in_ns: int) -> tuple[ReturnType, Message | None]:
        if self.bridge is not None:
            return ReturnType.OK, self._exchange(k, msg, t_in_ns)  # type: ignore[arg-type]
        return ReturnType.OK, self._force(msg, t_in_ns)

    def on_safe_stop(self, ramp_s: float) -> None:
        self._stop_asked = True
        if self.bridge is not None:
            self.bridge.start_safe_stop(ramp_s)
            return
        assert self.numerics is not None
        self.numerics.start_safe_stop()

    def safe_stop_tick(self, k: int) -> Message | None:
        if self.bridge is None or self.bridge.lifecycle.value != "active":
            return None
        return self._exchange(k, None, time.monotonic_ns())

    def safe_stop_input(self, k: int, msg: Message, t_in_ns: int) -> Message | None:
        if self.bridge is not None:
            return None  # the bridge's own ramp runs on the clock (safe_stop_tick)
        return self._force(msg, t_in_ns)

    def safe_stop_done(self) -> bool:
        return self.bridge is None or self.bridge.safe_stop_done

    def on_deactivate(self) -> None:
        if self.bridge is not None:
            log.info("bridge %s: %s", self.bridge.NAME, json.dumps(self.bridge.stats.as_dict()))
            self.bridge.deactivate()

    def on_cleanup(self) -> None:
        if self.bridge is not None:
            self.bridge.shutdown()

    def on_error(self, exc: BaseException) -> bool:
        if self.bridge is not None:
            self.bridge.handle_error()
        return False

    def manifest(self) -> dict[str, Any]:
        return {"node": self.NAME, "backend": self.cfg.rig.backend, "law": self.cfg.rig.law.label()}
