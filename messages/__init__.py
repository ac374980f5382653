"""Messages exchanged by rths nodes: each defined once, with its wire layout and JSON Schema.

- :mod:`messages.codes` — message types, reasons, actions, node ids and states, rig flags.
- :mod:`messages.definitions` — the wire messages (frozen dataclasses).
- :mod:`messages.wire` — header and payload layout, :func:`encode`, :func:`decode` (never raises),
  :class:`Decoder` with :class:`DecodeStats`.
- :mod:`messages.keys` — Zenoh key expressions under ``rths/<run_id>/`` and node names.
- :mod:`messages.records` — the MCAP log records (step, event, status).
- :mod:`messages.schema` — JSON Schemas generated from the definitions.
- :mod:`messages.serialization` — :func:`stringify` for golden tests.

The names most code needs are re-exported here.
"""

from messages.codes import (
    CommandAction,
    LifecycleState,
    MessageType,
    NodeId,
    Reason,
    RigFlags,
    Severity,
)
from messages.definitions import (
    MESSAGE_CLASSES,
    Command,
    ControllerOutput,
    Event,
    Message,
    NumericalOutput,
    RigOutput,
    Status,
)
from messages.keys import Keys, new_run_id, validate_run_id
from messages.records import EventRecord, StatusRecord, StepRecord
from messages.wire import (
    Decoded,
    Decoder,
    DecodeStats,
    Encoder,
    Header,
    Rejection,
    RejectReason,
    decode,
    encode,
    run_tag,
)

__all__ = [
    "MESSAGE_CLASSES",
    "Command",
    "CommandAction",
    "ControllerOutput",
    "DecodeStats",
    "Decoded",
    "Decoder",
    "Encoder",
    "Event",
    "EventRecord",
    "Header",
    "Keys",
    "LifecycleState",
    "Message",
    "MessageType",
    "NodeId",
    "NumericalOutput",
    "Reason",
    "RejectReason",
    "Rejection",
    "RigFlags",
    "RigOutput",
    "Severity",
    "Status",
    "StatusRecord",
    "StepRecord",
    "decode",
    "encode",
    "new_run_id",
    "run_tag",
    "validate_run_id",
]
