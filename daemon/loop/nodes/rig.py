"""The rig node: the rig backend (``rig.backend``) stepped per ControllerOutput(k)."""

from __future__ import annotations

import json
import logging
import time
from typing import TYPE_CHECKING, Any

from daemon.lifecycle import ReturnType
from daemon.loop.node import LoopNode, StepFaultError
from daemon.rig.interface import RigBackend, RigCommand, RigEvent
from daemon.rig.registry import create_backend
from daemon.rig.report import report_line
from messages.codes import LifecycleState, Reason, Severity
from messages.definitions import ControllerOutput, Message, RigOutput
from messages.keys import RIG, Keys

if TYPE_CHECKING:
    from daemon.config.root import RthsConfig

__all__ = ["RigNode"]

log = logging.getLogger("rths.rig")


class RigNode(LoopNode):
    """The rig: u_c(k) to the actuator, the measured x_m(k) and damper force F_ss(k) back.

    The backend (``virtual``, ``udp``, ``openfresco``: :mod:`daemon.rig`) is chosen by
    configuration; this node never asks which. An interlock or watchdog trip of the backend is
    a fault with its reason. During a safe stop the backend ramps the actuator to neutral with
    zero current, stepped on this node's own clock, until the rig's measurements confirm it (or
    the backend gives up: "safe stop unconfirmed"). The node's log ends with the backend's
    report (:mod:`daemon.rig.report`), which the run summary reads.
    """

    NAME = RIG
    INPUT = ControllerOutput
    STOP_CLOCKED = True

    def __init__(self, cfg: RthsConfig) -> None:
        super().__init__(cfg)
        self.backend: RigBackend = create_backend(cfg)
        self._cmd = RigCommand()
        self._stop_asked = False
        self._fault: RigEvent | None = None

    def input_key(self, keys: Keys) -> str:
        return keys.controller_out

    def on_configure(self) -> None:
        if self.backend.configure() is not ReturnType.OK:
            msg = self.backend.error_message
            log.error("%s", report_line(self.backend, error=msg))
            raise RuntimeError(f"rig backend {self.backend.NAME}: {msg}")

    def on_activate(self) -> None:
        if self.backend.activate() is not ReturnType.OK:
            raise RuntimeError(f"rig backend {self.backend.NAME}: {self.backend.error_message}")

    def _exchange(self, k: int, msg: ControllerOutput | None, t_in_ns: int) -> RigOutput:
        """One step of the backend; a trip outside a safe stop raises its fault."""
        backend = self.backend
        cmd = self._cmd
        cmd.step = k
        if msg is not None:
            cmd.u_c, cmd.x_t, cmd.v_t = msg.u_c, msg.x_t, msg.v_t
            cmd.v_body, cmd.v_bogie = msg.v_body, msg.v_bogie
        rv = backend.exchange(cmd)
        trip = None
        for ev in backend.drain_events():
            level = logging.ERROR if ev.reason is Reason.SAFE_STOP_UNCONFIRMED else logging.WARNING
            if ev.severity is Severity.INFO:
                level = logging.INFO
            log.log(
                level, "step %d: %s %s: %s", ev.step, ev.severity.name, ev.reason.name, ev.message
            )
            if trip is None and ev.severity in (Severity.INTERLOCK, Severity.FAULT):
                trip = ev
                if self._fault is None and ev.reason is not Reason.SAFE_STOP_UNCONFIRMED:
                    self._fault = ev
        if not self._stop_asked:
            if rv is ReturnType.ERROR:
                raise StepFaultError(Reason.HARDWARE_ERROR, f"rig backend: {backend.error_message}")
            if trip is not None:
                raise StepFaultError(trip.reason, trip.message, trip.value)
        st = backend.state
        us = (time.monotonic_ns() - t_in_ns) / 1e3
        return RigOutput(st.force, st.current_cmd, st.current, st.x_m, st.v_m, us, st.flags)

    def step(self, k: int, msg: Message, t_in_ns: int) -> tuple[ReturnType, Message | None]:
        return ReturnType.OK, self._exchange(k, msg, t_in_ns)  # type: ignore[arg-type]

    def on_safe_stop(self, ramp_s: float) -> None:
        self._stop_asked = True
        self.backend.start_safe_stop(ramp_s)

    def safe_stop_tick(self, k: int) -> Message | None:
        if self.backend.lifecycle is not LifecycleState.ACTIVE:
            return None
        return self._exchange(k, None, time.monotonic_ns())

    def safe_stop_done(self) -> bool:
        return self.backend.safe_stop_done

    def safe_stop_problem(self) -> tuple[Reason, float, str] | None:
        if self.backend.safe_stop_confirmed is False:
            x_m = self.backend.state.x_m
            return Reason.SAFE_STOP_UNCONFIRMED, x_m, self.backend.safe_stop_detail
        return None

    def on_deactivate(self) -> None:
        log.info("backend %s: %s", self.backend.NAME, json.dumps(self.backend.stats.as_dict()))
        self.backend.deactivate()
        log.info("%s", report_line(self.backend, self._fault, self.backend.error_message))

    def on_cleanup(self) -> None:
        self.backend.shutdown()

    def on_error(self, exc: BaseException) -> bool:
        self.backend.handle_error()
        return False

    def manifest(self) -> dict[str, Any]:
        return {
            "node": self.NAME,
            "backend": self.cfg.rig.backend,
            "endpoint": self.backend.endpoint,
            "law": self.cfg.rig.law.label(),
        }
