"""The records of an rths MCAP log: one frozen dataclass per channel, JSON-encoded.

A :class:`StepRecord` holds everything about one step; :class:`EventRecord` a fault, interlock
or notice; :class:`StatusRecord` a node's periodic status (with its decoder's rejection counts).
Their JSON Schemas come from these definitions (:func:`messages.schema.json_schema`), so
Foxglove can plot every numeric field. Optional fields (``None``) are left out of the JSON: a
missed step has no rig values, say, and plots show a gap.

Times: ``*_ns`` fields are ``time.monotonic_ns()`` of the process named; the MCAP ``log_time``
of each message is wall-clock ns (``time.time_ns()``) so playback tools order by real time.
"""

from __future__ import annotations

import json
import operator
from collections.abc import Sequence
from dataclasses import MISSING, dataclass, field, fields
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

if TYPE_CHECKING:
    from messages.definitions import Message

    Sent = tuple[int, Message]
    """A node output and its sender's ``time.monotonic_ns()`` at sending."""

__all__ = [
    "ATTACH_CONFIG",
    "ATTACH_MANIFEST",
    "EVENT_TOPIC",
    "META_RECOVERY",
    "META_RESULT",
    "META_RT",
    "META_RUN",
    "RECORD_CLASSES",
    "STATUS_TOPIC",
    "STEP_TOPIC",
    "EventRecord",
    "Record",
    "StatusRecord",
    "StepRecord",
    "record_from_dict",
    "record_from_json",
    "record_to_dict",
    "record_to_json",
    "step_record",
]

STEP_TOPIC = "/rths/step"
EVENT_TOPIC = "/rths/event"
STATUS_TOPIC = "/rths/status"

META_RUN = "rths.run"
"""Metadata written at the start: run id, start time, versions, machine."""
META_RT = "rths.rt"
"""Metadata: the real-time settings that took effect (scheduler, affinity, mlockall, gc)."""
META_RESULT = "rths.result"
"""Metadata written by a clean finish: outcome, reason, exit code, recorder counts."""
META_RECOVERY = "rths.recovery"
"""Metadata added by ``rths recover``: the source file and where it was cut."""
ATTACH_CONFIG = "config.json"
"""Attachment: the run's full configuration as JSON."""
ATTACH_MANIFEST = "model.json"
"""Attachment: the manifest of the numerical model used."""


def _f(doc: str, unit: str = "", default: Any = MISSING, enum: tuple[str, ...] = ()) -> Any:
    meta = {"unit": unit, "doc": doc}
    if enum:
        meta["enum"] = enum
    if default is MISSING:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


def _opt(doc: str, unit: str = "") -> Any:
    return _f(doc, unit, default=None)


class Record:
    """Base of the MCAP log records: :attr:`TOPIC` is its channel, :attr:`SCHEMA_NAME` schema."""

    __slots__ = ()
    TOPIC: ClassVar[str]
    SCHEMA_NAME: ClassVar[str]


@dataclass(frozen=True, slots=True)
class StepRecord(Record):
    """Everything about one step of the loop, as the supervisor closed it.

    Every output that reached the supervisor is here, on time or late: the verdict is
    ``deadline_miss`` (F_ss(k) did not reach the numerical node by its deadline, so step k+1
    integrated with the last good force, ``f_ss_applied``) and the arrival is in the
    latencies; ``missing`` names the outputs that never came.

    Latencies are differences of ``monotonic_ns`` times of one host: ``lat_numerical_us`` =
    NumericalOutput sent − slot k's start (wake-up and compute), ``lat_controller_us`` =
    ControllerOutput sent − NumericalOutput sent, ``lat_rig_us`` = RigOutput sent −
    ControllerOutput sent, ``lat_return_us`` = RigOutput received by the supervisor − RigOutput
    sent, ``lat_step_us`` = RigOutput received by the supervisor − slot k's start, and
    ``force_latency_us`` = F_ss(k) received by the numerical node − slot k's start (what its
    deadline is judged on).
    """

    TOPIC: ClassVar[str] = STEP_TOPIC
    SCHEMA_NAME: ClassVar[str] = "rths.StepRecord"

    step: int = _f("step index k")
    t: float = _f("planned end time of step k, k·dt, from the start of the run", "s")
    tick_ns: int = _f("planned start of step k: the numerical node's slot k (monotonic)", "ns")
    deadline_miss: bool = _f("F_ss(k) did not reach the numerical node by its deadline")
    held: bool = _f("F_ss(k) did not arrive in time: the last good force is held for step k+1")
    consecutive_misses: int = _f("deadline misses in a row, this step included")
    f_ss_applied: float = _f("force the numerical step k+1 integrated with (F_ss(k), or held)", "N")
    wake_late_us: float | None = _opt("the numerical node woke this late for slot k", "us")
    skipped_slots: int | None = _opt("clock slots that passed without a step before step k")
    missing: str | None = _opt("outputs of step k that never reached the supervisor (nodes)")
    # numerical substructure
    r: float | None = _opt("track irregularity under the front wheelset", "m")
    u_ss: float | None = _opt("front secondary suspension relative displacement", "m")
    a_body: float | None = _opt("car body vertical acceleration at its centre of mass", "m/s^2")
    v_body: float | None = _opt("car body vertical velocity at the front damper", "m/s")
    v_bogie: float | None = _opt("front bogie vertical velocity", "m/s")
    # controller: ATS and actuator
    x_t: float | None = _opt("target displacement", "m")
    v_t: float | None = _opt("target velocity", "m/s")
    u_c: float | None = _opt("ATS-compensated actuator command", "m")
    x_m: float | None = _opt("measured actuator displacement", "m")
    v_m: float | None = _opt("measured actuator velocity", "m/s")
    a0: float | None = _opt("ATS coefficient a0 = 1/A", "")
    a1: float | None = _opt("ATS coefficient a1 = τ/A", "s")
    a2: float | None = _opt("ATS coefficient a2 = τ²/(2A)", "s^2")
    ats_observed: bool | None = _opt("the ATS adapted on x_m(k−1) before commanding u_c(k)")
    # rig: MR damper
    f_ss: float | None = _opt("measured front secondary damper force F_ss(k)", "N")
    current_cmd: float | None = _opt("damper current asked for by the semi-active law", "A")
    current: float | None = _opt("damper current in effect", "A")
    stroke_velocity: float | None = _opt("damper stroke velocity", "m/s")
    rig_flags: int | None = _opt("rig status bits, messages.codes.RigFlags")
    # timing
    lat_numerical_us: float | None = _opt("slot k's start → NumericalOutput sent", "us")
    lat_controller_us: float | None = _opt("hop: NumericalOutput → ControllerOutput sent", "us")
    lat_rig_us: float | None = _opt("hop: ControllerOutput sent → RigOutput sent", "us")
    lat_return_us: float | None = _opt("hop: RigOutput sent → received by the supervisor", "us")
    lat_step_us: float | None = _opt("whole step: slot k's start → RigOutput received", "us")
    force_latency_us: float | None = _opt("slot k's start → F_ss(k) at the numerical node", "us")
    deadline_us: float | None = _opt(
        "the step's deadline: on time iff F_ss(k) reaches the numerical node within this of "
        "slot k's start",
        "us",
    )
    compute_numerical_us: float | None = _opt("numerical node compute time", "us")
    compute_controller_us: float | None = _opt("controller node compute time", "us")
    compute_rig_us: float | None = _opt("rig node compute time", "us")


_SEVERITIES = ("INFO", "WARNING", "FAULT", "INTERLOCK")


@dataclass(frozen=True, slots=True)
class EventRecord(Record):
    """A fault, an interlock, a warning or a notice (run start/end), with its reason."""

    TOPIC: ClassVar[str] = EVENT_TOPIC
    SCHEMA_NAME: ClassVar[str] = "rths.EventRecord"

    mono_ns: int = _f("supervisor time.monotonic_ns() when the event was recorded", "ns")
    node: str = _f("node the event concerns (messages.keys names)")
    severity: str = _f("messages.codes.Severity name", enum=_SEVERITIES)
    reason: str = _f("messages.codes.Reason name")
    code: int = _f("messages.codes.Reason value")
    message: str = _f("human-readable description")
    step: int | None = _opt("step index at which it happened")
    value: float | None = _opt("the value that tripped it (units per reason)")


@dataclass(frozen=True, slots=True)
class StatusRecord(Record):
    """A node's periodic status, with its decoder's rejection counts by reason."""

    TOPIC: ClassVar[str] = STATUS_TOPIC
    SCHEMA_NAME: ClassVar[str] = "rths.StatusRecord"

    mono_ns: int = _f("supervisor time.monotonic_ns() when the status was received", "ns")
    node: str = _f("reporting node")
    state: str = _f("messages.codes.LifecycleState name")
    steps: int = _f("steps processed so far")
    rejected: int = _f("inputs rejected so far")
    by_reason: dict[str, int] = _f("rejections by messages.wire.RejectReason name")
    compute_max_us: float | None = _opt("longest step computation since the last status", "us")


RECORD_CLASSES: dict[str, type[Record]] = {
    c.TOPIC: c for c in (StepRecord, EventRecord, StatusRecord)
}
"""Record class of every rths MCAP channel, by topic."""

_R = TypeVar("_R", bound=Record)

_NAMES: dict[type, tuple[str, ...]] = {}
_GETTERS: dict[type, operator.attrgetter[Any]] = {}
_REQUIRED: dict[type, frozenset[str]] = {}
for _c in RECORD_CLASSES.values():
    _fl = fields(_c)  # type: ignore[arg-type]
    _NAMES[_c] = tuple(f.name for f in _fl)
    _GETTERS[_c] = operator.attrgetter(*_NAMES[_c])
    _REQUIRED[_c] = frozenset(f.name for f in _fl if f.default is MISSING)


def record_to_dict(rec: Record) -> dict[str, Any]:
    """Field name → value, leaving out fields that are None."""
    cls = type(rec)
    return {k: v for k, v in zip(_NAMES[cls], _GETTERS[cls](rec), strict=True) if v is not None}


def record_to_json(rec: Record) -> bytes:
    """Compact JSON of a record (None fields left out; non-finite floats become null)."""
    try:
        return json.dumps(record_to_dict(rec), separators=(",", ":"), allow_nan=False).encode()
    except ValueError:  # a NaN or an infinity: JSON has none; write null (a gap in plots)
        d = {
            k: (None if isinstance(v, float) and v - v != 0.0 else v)
            for k, v in record_to_dict(rec).items()
        }
        return json.dumps(d, separators=(",", ":")).encode()


def record_from_dict(cls: type[_R], data: dict[str, Any]) -> _R:
    """Build a record from a decoded JSON object; unknown keys are ignored.

    Raises
    ------
    ValueError
        A required field is missing.
    """
    missing = _REQUIRED[cls] - data.keys()
    if missing:
        raise ValueError(f"{cls.__name__} lacks {sorted(missing)}")
    return cls(**{k: data[k] for k in _NAMES[cls] if k in data})


def record_from_json(cls: type[_R], data: bytes | str) -> _R:
    """Build a record from its JSON (see :func:`record_from_dict`)."""
    obj = json.loads(data)
    if not isinstance(obj, dict):
        raise ValueError(f"{cls.__name__} JSON must be an object, got {type(obj).__name__}")
    return record_from_dict(cls, obj)


def _us(later: int, earlier: int) -> float:
    return (later - earlier) / 1e3


def step_record(
    *,
    step: int,
    t: float,
    tick_ns: int,
    deadline_miss: bool,
    consecutive_misses: int,
    f_ss_applied: float,
    numerical: Sent | None,
    controller: Sent | None,
    rig: Sent | None,
    rig_received_ns: int | None,
    force_latency_us: float | None = None,
    deadline_us: float | None = None,
    missing: Sequence[str] = (),
) -> StepRecord:
    """The :class:`StepRecord` of step k from the node outputs that arrived for it.

    Latencies are differences of ``time.monotonic_ns()`` times (one host); one whose two ends
    did not both arrive is left out, as are the signals of a message that did not arrive. The
    measured x_m, v_m are the rig's (it is the actuator).

    Parameters
    ----------
    step, t, tick_ns
        Step index, planned time (s) and the planned start of its slot (ns).
    deadline_miss, consecutive_misses, f_ss_applied
        The verdict on the step and the force (N) numerical step k+1 integrated with.
    numerical, controller, rig
        ``(send_ns, msg)`` of NumericalOutput(k), ControllerOutput(k), RigOutput(k), or None.
    rig_received_ns
        When the supervisor received RigOutput(k) (ns, ``time.monotonic_ns()``), or None.
    force_latency_us
        Slot k's start → F_ss(k) at the numerical node (µs), as it reported, or None.
    deadline_us
        The deadline the step was judged against (µs, ``loop.deadline_s``).
    missing
        Names of the nodes whose output of step k never came.
    """
    v: dict[str, Any] = {}
    n_ns = c_ns = r_ns = None
    if numerical is not None:
        n_ns, m = numerical
        v.update(
            r=m.r, u_ss=m.u_ss, a_body=m.a_body, v_body=m.v_body, v_bogie=m.v_bogie,
            lat_numerical_us=_us(n_ns, tick_ns), compute_numerical_us=m.compute_us,
            wake_late_us=m.wake_late_us, skipped_slots=m.skipped,
        )  # fmt: skip
    if controller is not None:
        c_ns, m = controller
        v.update(
            x_t=m.x_t, v_t=m.v_t, u_c=m.u_c, a0=m.a0, a1=m.a1, a2=m.a2,
            ats_observed=bool(m.observed), compute_controller_us=m.compute_us,
        )  # fmt: skip
        if n_ns is not None:
            v["lat_controller_us"] = _us(c_ns, n_ns)
    if rig is not None:
        r_ns, m = rig
        v.update(
            x_m=m.stroke, v_m=m.stroke_velocity, f_ss=m.f_ss, current_cmd=m.current_cmd,
            current=m.current, stroke_velocity=m.stroke_velocity, rig_flags=m.flags,
            compute_rig_us=m.compute_us,
        )  # fmt: skip
        if c_ns is not None:
            v["lat_rig_us"] = _us(r_ns, c_ns)
        if rig_received_ns is not None:
            v["lat_return_us"] = _us(rig_received_ns, r_ns)
    if rig_received_ns is not None:
        v["lat_step_us"] = _us(rig_received_ns, tick_ns)
    return StepRecord(
        step=step,
        t=t,
        tick_ns=tick_ns,
        deadline_miss=deadline_miss,
        held=deadline_miss,
        consecutive_misses=consecutive_misses,
        f_ss_applied=f_ss_applied,
        force_latency_us=force_latency_us,
        deadline_us=deadline_us,
        missing=",".join(missing) or None,
        **v,
    )
