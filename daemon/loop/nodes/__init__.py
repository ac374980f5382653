"""The loop's node processes, one module each; none imports another."""

from __future__ import annotations

from daemon.loop.node import LoopNode
from messages.keys import CONTROLLER, LOOP_NODES, NUMERICAL, RIG

__all__ = ["node_class"]


def node_class(name: str) -> type[LoopNode]:
    """The node class of ``name`` (one of :data:`messages.keys.LOOP_NODES`)."""
    if name == NUMERICAL:
        from daemon.loop.nodes.numerical import NumericalNode

        return NumericalNode
    if name == CONTROLLER:
        from daemon.loop.nodes.controller import ControllerNode

        return ControllerNode
    if name == RIG:
        from daemon.loop.nodes.rig import RigNode

        return RigNode
    raise ValueError(f"unknown node {name!r}; nodes are {', '.join(LOOP_NODES)}")
