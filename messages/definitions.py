"""The wire messages of the real-time loop: one frozen dataclass per message.

Each class is the single definition of its message. The order of its fields is the order of its
fixed little-endian payload (:mod:`messages.wire`); each field's metadata gives its wire type
(``f64``, ``u32`` or ``u64``), its unit and a description, from which :mod:`messages.schema`
builds the JSON Schemas. The step index ``k`` and the send time are in the header, not here.

Per step ``k`` (DESIGN.md, "Real-time loop"), on the numerical node's clock::

    numerical --NumericalOutput(k)--> controller --ControllerOutput(k)--> rig
    rig --RigOutput(k)--> numerical (the force of step k+1), controller (its x_m(k))
    every output --> supervisor (records and judges the step)

Units are SI (m, s, N, A); times inside a process are ``time.monotonic_ns()``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import MISSING, dataclass, field, fields
from enum import IntEnum
from typing import Any, ClassVar, TypeVar

from messages.codes import CommandAction, LifecycleState, MessageType, NodeId, Reason, Severity

__all__ = [
    "MESSAGE_CLASSES",
    "Command",
    "ControllerOutput",
    "Event",
    "Message",
    "NumericalOutput",
    "RigOutput",
    "Status",
    "f64",
    "text",
    "u32",
    "u64",
]


def f64(doc: str, unit: str = "") -> Any:
    """A float64 payload field; non-finite values are rejected on decode."""
    return field(metadata={"wire": "d", "unit": unit, "doc": doc})


def u32(doc: str, enum: type[IntEnum] | None = None) -> Any:
    """A uint32 payload field: a code (``enum`` given: unknown values are rejected) or flags."""
    return field(metadata={"wire": "I", "unit": "", "doc": doc, "enum": enum})


def u64(doc: str) -> Any:
    """A uint64 payload field: a counter or a step index."""
    return field(metadata={"wire": "Q", "unit": "", "doc": doc})


def text(doc: str, size: int) -> Any:
    """A fixed-size UTF-8 text field of ``size`` bytes: shorter text is padded with NUL bytes,
    longer text cut at a character boundary; invalid UTF-8 is rejected on decode."""
    return field(metadata={"wire": f"{size}s", "unit": "", "doc": doc, "text": size})


class Message:
    """Base of every wire message; :attr:`TYPE` is its :class:`MessageType`."""

    __slots__ = ()
    TYPE: ClassVar[MessageType]


MESSAGE_CLASSES: dict[MessageType, type[Message]] = {}
"""Every wire message class by its type, in :class:`MessageType` order."""

_M = TypeVar("_M", bound=type[Message])


def _plain_store_init(cls: type[Message]) -> Callable[..., None]:
    """An ``__init__`` for the frozen slotted dataclass ``cls`` that stores each field plainly.

    The ``__init__`` dataclasses write for a frozen class sets every field through
    ``object.__setattr__``, a call through a slot wrapper: 0.1–0.4 µs a field on the 2-core
    VM, so 2–5 µs to build a message of 12 fields, and a loop step builds six. This one turns
    the instance into an unfrozen twin of ``cls`` (the same slots, so the same layout: CPython
    allows the ``__class__`` assignment), stores the fields as plain attribute stores, and
    turns it back: three times faster, and the object is the same in every respect (frozen,
    equal, hashed and printed alike). Fields have no defaults (checked).
    """
    flds = fields(cls)  # type: ignore[arg-type]
    if any(f.default is not MISSING or f.default_factory is not MISSING for f in flds):
        raise TypeError(f"{cls.__name__}: a message field has a default")  # pragma: no cover
    names = [f.name for f in flds]
    twin = type(f"_{cls.__name__}Unfrozen", cls.__bases__, {"__slots__": tuple(names)})
    body = "".join(f"    self.{n} = {n}\n" for n in names)
    src = (
        f"def __init__(self, {', '.join(names)}):\n"
        "    _object_setattr(self, '__class__', _twin)\n"
        f"{body}"
        "    self.__class__ = _cls\n"
    )
    scope: dict[str, Any] = {"_object_setattr": object.__setattr__, "_twin": twin, "_cls": cls}
    exec(src, scope)
    init: Callable[..., None] = scope["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__doc__ = cls.__init__.__doc__
    init.__annotations__ = dict(cls.__init__.__annotations__)
    return init


def _register(cls: _M) -> _M:
    if cls.TYPE in MESSAGE_CLASSES:  # pragma: no cover - a programming error
        raise TypeError(f"message type {cls.TYPE!r} defined twice")
    cls.__init__ = _plain_store_init(cls)  # type: ignore[assignment,misc]
    MESSAGE_CLASSES[cls.TYPE] = cls
    return cls


@_register
@dataclass(frozen=True, slots=True)
class NumericalOutput(Message):
    """numerical → controller and supervisor: y(k) of the numerical substructure.

    The numerical node is the run's clock: step k starts at its slot k, integrating with the
    force ``f_ss`` = F_ss(k−1) if RigOutput(k−1) reached it by its deadline, else the last good
    force held (``held``). The timing fields make the deadline decision explicit on the wire.
    """

    TYPE: ClassVar[MessageType] = MessageType.NUMERICAL_OUTPUT
    u_ss: float = f64("front secondary suspension relative displacement u_ss(k)", "m")
    a_body: float = f64("car body vertical acceleration at its centre of mass", "m/s^2")
    v_body: float = f64("car body vertical velocity at the front damper (skyhook v_c)", "m/s")
    v_bogie: float = f64("front bogie vertical velocity", "m/s")
    r: float = f64("track irregularity under the front wheelset at t_k, positive up", "m")
    f_ss: float = f64("damper force the step was integrated with: F_ss(k−1), or held", "N")
    compute_us: float = f64("time spent computing the step in the node", "us")
    wake_late_us: float = f64("the node woke this long after slot k's planned start", "us")
    f_latency_us: float = f64("slot k−1's start → RigOutput(k−1) arrival here; 0 if none", "us")
    slot_ns: int = u64("planned start of slot k, time.monotonic_ns() of the node")
    held: int = u32("1: RigOutput(k−1) missed its deadline, the last good force was held")
    skipped: int = u32("clock slots passed without a step before this one (a late wake-up)")


@_register
@dataclass(frozen=True, slots=True)
class ControllerOutput(Message):
    """controller → rig and supervisor: the ATS-compensated command u_c(k) for the rig.

    The rig is the actuator: the displacement it reaches comes back in RigOutput(k), and the
    controller adapts on it before commanding k+1.
    """

    TYPE: ClassVar[MessageType] = MessageType.CONTROLLER_OUTPUT
    x_t: float = f64("target displacement, u_ss(k)", "m")
    v_t: float = f64("target velocity, v_body − v_bogie", "m/s")
    u_c: float = f64("ATS-compensated actuator command u_c(k)", "m")
    a0: float = f64("ATS coefficient a0 = 1/A (amplitude), as used for u_c(k)", "")
    a1: float = f64("ATS coefficient a1 = τ/A (delay), as used for u_c(k)", "s")
    a2: float = f64("ATS coefficient a2 = τ²/(2A), as used for u_c(k)", "s^2")
    v_body: float = f64("car body velocity at the damper, passed on for the skyhook law", "m/s")
    v_bogie: float = f64("front bogie velocity, passed on for the skyhook law", "m/s")
    compute_us: float = f64("time spent computing the step in the node", "us")
    observed: int = u32("1: the ATS adapted on the rig's x_m(k−1) before u_c(k); 0: it missed")


@_register
@dataclass(frozen=True, slots=True)
class RigOutput(Message):
    """rig → numerical and supervisor: the measured damper force F_ss(k); closes step k."""

    TYPE: ClassVar[MessageType] = MessageType.RIG_OUTPUT
    f_ss: float = f64("front secondary damper force F_ss(k), positive resisting extension", "N")
    current_cmd: float = f64("damper current asked for by the semi-active law", "A")
    current: float = f64("damper current in effect (after the coil's lag)", "A")
    stroke: float = f64("damper stroke the force was produced at, x_m(k)", "m")
    stroke_velocity: float = f64("damper stroke velocity", "m/s")
    compute_us: float = f64("time spent computing the step in the node", "us")
    flags: int = u32("status bits, messages.codes.RigFlags")


@_register
@dataclass(frozen=True, slots=True)
class Command(Message):
    """supervisor (or a node's watchdog) → all nodes: start, safe stop or shut down, and why."""

    TYPE: ClassVar[MessageType] = MessageType.COMMAND
    action: CommandAction = u32("what to do, messages.codes.CommandAction", CommandAction)
    reason: Reason = u32("why, messages.codes.Reason", Reason)
    ramp_s: float = f64("time for the actuator to ramp to neutral and the current to zero", "s")


@_register
@dataclass(frozen=True, slots=True)
class Event(Message):
    """any node → supervisor: a fault, an interlock or a warning."""

    TYPE: ClassVar[MessageType] = MessageType.EVENT
    node: NodeId = u32("the node that raised it, messages.codes.NodeId", NodeId)
    severity: Severity = u32("how serious, messages.codes.Severity", Severity)
    reason: Reason = u32("what happened, messages.codes.Reason", Reason)
    value: float = f64("the value that tripped it (units per reason), or 0", "")
    message: str = text("what happened, in the node's words (a rig's own message)", 200)


@_register
@dataclass(frozen=True, slots=True)
class Status(Message):
    """any node → supervisor, a few times a second: state and input health."""

    TYPE: ClassVar[MessageType] = MessageType.STATUS
    node: NodeId = u32("the reporting node, messages.codes.NodeId", NodeId)
    state: LifecycleState = u32("lifecycle state, messages.codes.LifecycleState", LifecycleState)
    steps: int = u64("steps processed so far")
    rejected: int = u64("inputs rejected by the node's decoder so far")
    compute_max_us: float = f64("longest step computation since the last status", "us")
