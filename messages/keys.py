"""Zenoh key expressions of a run, and the names of the nodes.

Every key of a run lives under ``rths/<run_id>/`` so two benches on one network never cross;
a replay publishes under ``rths_replay/<run_id>/`` (:meth:`Keys.replay`)::

    rths/<run_id>/out/numerical        NumericalOutput  numerical → controller, supervisor
    rths/<run_id>/out/controller       ControllerOutput controller → rig, supervisor
    rths/<run_id>/out/rig              RigOutput        rig → numerical, controller, supervisor
    rths/<run_id>/command              Command          supervisor → all (a node watchdog → all)
    rths/<run_id>/event/<node>         Event            node → supervisor
    rths/<run_id>/status/<node>        Status           node → supervisor
    rths/<run_id>/alive/<node>         liveliness token of each node
    rths/<run_id>/info/<node>          queryable: the node's manifest and RT settings (JSON)
    rths/<run_id>/log/<name>           each MCAP record as it is written (record JSON,
                                       attachment log_time u64 LE ns); a replay uses the same
                                       under rths_replay/<run_id>/log/<name>
"""

from __future__ import annotations

import re
import secrets
import time
from dataclasses import dataclass, field

from messages.codes import MessageType, NodeId

__all__ = [
    "CONTROLLER",
    "LOOP_NODES",
    "NODES",
    "NODE_IDS",
    "NUMERICAL",
    "RECORDER",
    "REPLAY_ROOT",
    "RIG",
    "ROOT",
    "SUPERVISOR",
    "InvalidRunIdError",
    "Keys",
    "new_run_id",
    "validate_run_id",
]

NUMERICAL = "numerical"
CONTROLLER = "controller"
RIG = "rig"
SUPERVISOR = "supervisor"
RECORDER = "recorder"

LOOP_NODES: tuple[str, ...] = (NUMERICAL, CONTROLLER, RIG)
"""The nodes the supervisor waits for and clocks, in chain order."""
NODES: tuple[str, ...] = (*LOOP_NODES, SUPERVISOR)
"""Every process of a run."""
NODE_IDS: dict[str, NodeId] = {
    NUMERICAL: NodeId.NUMERICAL,
    CONTROLLER: NodeId.CONTROLLER,
    RIG: NodeId.RIG,
    SUPERVISOR: NodeId.SUPERVISOR,
    RECORDER: NodeId.RECORDER,
}
"""Node name → the id carried in Event and Status messages."""

ROOT = "rths"
REPLAY_ROOT = "rths_replay"

_KEY_CHUNK = re.compile(r"[A-Za-z0-9_.-]+")
_RUN_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


class InvalidRunIdError(ValueError):
    """A run id that cannot be one chunk of a key expression."""

    def __init__(self, run_id: object) -> None:
        super().__init__(
            f"invalid run id {run_id!r}: 1-64 characters from A-Z a-z 0-9 _ . -, "
            "starting with a letter or digit"
        )
        self.run_id = run_id


def validate_run_id(run_id: str) -> str:
    """Return ``run_id`` if it is a valid run id, else raise :class:`InvalidRunIdError`."""
    if not isinstance(run_id, str) or _RUN_ID.fullmatch(run_id) is None:
        raise InvalidRunIdError(run_id)
    return run_id


def new_run_id(now: float | None = None) -> str:
    """A fresh run id: UTC time to the second and 4 random hex digits, ``20250101T120000-ab12``."""
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime(time.time() if now is None else now))
    return f"{stamp}-{secrets.token_hex(2)}"


@dataclass(frozen=True)
class Keys:
    """Every key expression of one run.

    Parameters
    ----------
    run_id
        The run's id (:func:`validate_run_id`).
    root
        First chunk of every key: ``"rths"`` for a live run, ``"rths_replay"`` for a replay.
    """

    run_id: str
    root: str = ROOT
    prefix: str = field(init=False)
    command: str = field(init=False)
    numerical_out: str = field(init=False)
    controller_out: str = field(init=False)
    rig_out: str = field(init=False)
    alive_all: str = field(init=False)
    events_all: str = field(init=False)
    status_all: str = field(init=False)
    info_all: str = field(init=False)
    everything: str = field(init=False)

    def __post_init__(self) -> None:
        validate_run_id(self.run_id)
        if self.root not in (ROOT, REPLAY_ROOT):
            raise ValueError(f"root must be {ROOT!r} or {REPLAY_ROOT!r}, got {self.root!r}")
        p = f"{self.root}/{self.run_id}"
        for name, value in (
            ("prefix", p),
            ("command", f"{p}/command"),
            ("numerical_out", f"{p}/out/{NUMERICAL}"),
            ("controller_out", f"{p}/out/{CONTROLLER}"),
            ("rig_out", f"{p}/out/{RIG}"),
            ("alive_all", f"{p}/alive/*"),
            ("events_all", f"{p}/event/*"),
            ("status_all", f"{p}/status/*"),
            ("log_all", f"{p}/log/*"),
            ("info_all", f"{p}/info/*"),
            ("everything", f"{p}/**"),
        ):
            object.__setattr__(self, name, value)

    @classmethod
    def replay(cls, run_id: str) -> Keys:
        """Keys of a replay of run ``run_id`` (``rths_replay/<run_id>/...``)."""
        return cls(run_id, REPLAY_ROOT)

    def output(self, node: str) -> str:
        """Output key of a loop node (``numerical``, ``controller`` or ``rig``)."""
        if node not in LOOP_NODES:
            raise ValueError(f"no output key for node {node!r}; loop nodes are {LOOP_NODES}")
        return f"{self.prefix}/out/{node}"

    def log(self, topic: str) -> str:
        """Key the records of MCAP channel ``topic`` go out on: ``/rths/step`` → ``…/log/step``
        (the recorder of a live run, ``rths replay`` under the replay root)."""
        name = str(topic).removeprefix(f"/{ROOT}/").strip("/")
        if not name or _KEY_CHUNK.fullmatch(name) is None:
            raise ValueError(f"topic {topic!r} cannot be one chunk of a key expression")
        return f"{self.prefix}/log/{name}"

    def alive(self, node: str) -> str:
        """Liveliness token key of a node."""
        return f"{self.prefix}/alive/{_node(node)}"

    def event(self, node: str) -> str:
        """Key a node publishes its events on."""
        return f"{self.prefix}/event/{_node(node)}"

    def status(self, node: str) -> str:
        """Key a node publishes its status on."""
        return f"{self.prefix}/status/{_node(node)}"

    def info(self, node: str) -> str:
        """Key of a node's info queryable (manifest and RT settings as JSON, not a wire message)."""
        return f"{self.prefix}/info/{_node(node)}"

    def node_of(self, key: str) -> str | None:
        """The node named by the last chunk of an alive/event/status/out key of this run."""
        head, _, node = str(key).rpartition("/")
        kinds = ("alive", "event", "status", "out", "info")
        if node in NODE_IDS and any(head == f"{self.prefix}/{k}" for k in kinds):
            return node
        return None

    def message_type(self, key: str) -> MessageType | None:
        """The message type carried on a key of this run (None for liveliness or other keys)."""
        key = str(key)
        fixed = {
            self.command: MessageType.COMMAND,
            self.numerical_out: MessageType.NUMERICAL_OUTPUT,
            self.controller_out: MessageType.CONTROLLER_OUTPUT,
            self.rig_out: MessageType.RIG_OUTPUT,
        }
        if key in fixed:
            return fixed[key]
        if self.node_of(key) is not None:
            if key.startswith(f"{self.prefix}/event/"):
                return MessageType.EVENT
            if key.startswith(f"{self.prefix}/status/"):
                return MessageType.STATUS
        return None


def _node(node: str) -> str:
    if node not in NODE_IDS:
        raise ValueError(f"unknown node {node!r}; nodes are {tuple(NODE_IDS)}")
    return node
