"""The controller node: ATS compensation and the actuator plant, per NumericalOutput(k)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from daemon.loop.node import LoopNode, ReturnType, check_finite
from daemon.loop.steps import ControllerStep, ControllerValues
from daemon.rig.registry import BACKENDS
from messages.definitions import ControllerOutput, Message, NumericalOutput, RigOutput
from messages.keys import Keys
from messages.wire import Decoded, Decoder

if TYPE_CHECKING:
    from daemon.config.root import RthsConfig

__all__ = ["ControllerNode"]


def _out(c: ControllerValues, v_body: float, v_bogie: float, us: float) -> ControllerOutput:
    x_t, v_t, u_c, x_m, v_m, a0, a1, a2 = c
    return ControllerOutput(x_t, v_t, u_c, x_m, v_m, a0, a1, a2, v_body, v_bogie, us)


class ControllerNode(LoopNode):
    """u_c(k) from u_ss(k) by ATS, x_m(k) from the plant; ramps the actuator home on a stop."""

    NAME = "controller"
    INPUT = NumericalOutput
    STOP_CLOCKED = True

    def __init__(self, cfg: RthsConfig) -> None:
        super().__init__(cfg)
        self.numerics: ControllerStep | None = None
        # a hardware rig is the actuator: adapt on its measured x_m (RigOutput), no plant model
        self.measured = BACKENDS[cfg.rig.backend].hardware
        self._meas: tuple[int, float, float] = (-1, math.nan, math.nan)
        self._rig_decoder: Decoder | None = None

    def input_key(self, keys: Keys) -> str:
        return keys.numerical_out

    def side_inputs(self, keys: Keys) -> list[tuple[str, Callable[[bytes], None]]]:
        if not self.measured:
            return []
        self._rig_decoder = Decoder(keys.run_id, (RigOutput,))
        return [(keys.rig_out, self._on_rig)]

    def _on_rig(self, data: bytes) -> None:
        # Zenoh's thread: keep the latest measurement; the step observes it
        dec = self._rig_decoder
        res = dec.decode(data) if dec is not None else None
        if isinstance(res, Decoded):
            m: RigOutput = res.msg  # type: ignore[assignment]
            self._meas = (res.header.step, m.stroke, m.stroke_velocity)

    def on_configure(self) -> None:
        self.numerics = ControllerStep(self.cfg, measured=self.measured)

    def on_activate(self) -> None:
        assert self.numerics is not None
        self.numerics.reset()

    def step(self, k: int, msg: Message, t_in_ns: int) -> tuple[ReturnType, Message | None]:
        ctl = self.numerics
        assert ctl is not None
        vb, vg = msg.v_body, msg.v_bogie  # type: ignore[attr-defined]
        if self.measured:
            km, x_m, v_m = self._meas
            if km == k - 1:  # RigOutput(k−1) answers the last command
                ctl.observe(x_m, v_m)
        c = ctl.step(msg.u_ss, vb, vg)  # type: ignore[attr-defined]
        check_finite(c, "the controller")
        return ReturnType.OK, _out(c, vb, vg, (time.monotonic_ns() - t_in_ns) / 1e3)

    def on_safe_stop(self, ramp_s: float) -> None:
        assert self.numerics is not None
        if not self.numerics.stopping:
            self.numerics.start_safe_stop(ramp_s)

    def safe_stop_tick(self, k: int) -> Message | None:
        assert self.numerics is not None
        t0 = time.monotonic_ns()
        c = self.numerics.safe_stop_step()
        return _out(c, 0.0, 0.0, (time.monotonic_ns() - t0) / 1e3)

    def safe_stop_done(self) -> bool:
        assert self.numerics is not None
        return self.numerics.ramp_done
