"""The numerical node: on Tick(k) (carrying F_ss(k−1)) it steps the numerical substructure."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

from daemon.lifecycle import ReturnType
from daemon.loop.node import LoopNode, check_finite
from daemon.loop.steps import LstmBackend, NumericalStep, PhysicsBackend, numerical_backend
from messages.definitions import Message, NumericalOutput, Tick
from messages.keys import NUMERICAL, Keys

if TYPE_CHECKING:
    from daemon.config.root import RthsConfig

__all__ = ["NumericalNode"]


class NumericalNode(LoopNode):
    """y(k) = [u_ss, a_body, v_body, v_bogie] and r(k) from the force the supervisor decided."""

    NAME = NUMERICAL
    INPUT = Tick

    def __init__(self, cfg: RthsConfig) -> None:
        super().__init__(cfg)
        self.numerics: NumericalStep | None = None

    def input_key(self, keys: Keys) -> str:
        return keys.tick

    def on_configure(self) -> None:
        self.numerics = NumericalStep(numerical_backend(self.cfg))

    def on_activate(self) -> None:
        assert self.numerics is not None
        self.numerics.reset()

    def step(self, k: int, msg: Message, t_in_ns: int) -> tuple[ReturnType, Message | None]:
        num = self.numerics
        assert num is not None
        f_ss = msg.f_ss  # type: ignore[attr-defined]
        vals = num.step(k, f_ss)
        check_finite(vals, "the numerical substructure")
        u, a, vb, vg, r = vals
        us = (time.monotonic_ns() - t_in_ns) / 1e3
        rc = ReturnType.DEACTIVATE if k + 1 >= num.n_steps else ReturnType.OK
        return rc, NumericalOutput(u, a, vb, vg, r, f_ss, us)

    def manifest(self) -> dict[str, Any]:
        num = self.numerics
        out: dict[str, Any] = {
            "node": self.NAME,
            "backend": self.cfg.numerical.backend,
            "dt_s": self.cfg.step_dt,
            "n_steps": None if num is None else num.n_steps,
        }
        be = None if num is None else num.backend
        if isinstance(be, LstmBackend):
            out["model_path"] = str(be.artifact.path)
            out["model_json"] = (be.artifact.path / "model.json").read_text(encoding="utf-8")
        elif isinstance(be, PhysicsBackend):
            out["bridge"] = self.cfg.bridge.kind
            out["n_modes"] = int(be.model.n_modes)
            out["substeps"] = int(be.model.substeps)
            out["contact"] = self.cfg.contact.model
        return out
