"""The result every lifecycle transition and every step returns, nodes and rig backends alike.

After ros2_control's ``return_type`` (``hardware_interface_return_values.hpp``): a step's or a
transition's outcome is a value, not an exception. The states themselves are
:class:`messages.codes.LifecycleState` (they travel in Status messages).
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["ReturnType"]


class ReturnType(IntEnum):
    """Result of a lifecycle transition or of one step (a node's, or a rig backend's write/read).

    ``OK``: it went through. ``ERROR``: it failed (the caller runs the error handling).
    ``DEACTIVATE``: it went through and asks to leave ACTIVE (a node at the end of its route, a
    rig backend tripped into its safe stop).
    """

    OK = 0
    ERROR = 1
    DEACTIVATE = 2
