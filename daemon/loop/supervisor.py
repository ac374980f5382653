"""The supervisor: it starts the run's clock, judges and records every step, and stops the rig.

The supervisor is off the loop's critical path: the numerical node is the clock (its slot k
starts step k, with the force of step k−1 if it came by its deadline, else the last good one),
and every node's output reaches the supervisor on the side. The supervisor

1. waits for the three nodes, then commands START;
2. closes each step k once its outputs are in — NumericalOutput(k), ControllerOutput(k),
   RigOutput(k), and NumericalOutput(k+1), which says whether step k's force made its deadline
   — or once each missing one is known lost (its node's output of a later step came: a
   publisher's messages arrive in order), or after the node's silence outlasted the hang limit
   (a node silent that long is hung: a fault), or, once the clock has sent its last step, at
   most 250 ms (the safe stop can reach a node before its last outputs); what never came is
   named in the record. A node behind the clock but alive is waited for, so a stalled machine
   still records every step as it was taken, and the run replays exactly. Every output that came,
   on time or late, is in the step's :class:`~messages.records.StepRecord`. Silence is judged
   only while the supervisor itself runs on time (after a wake-up 5 ms late, not for 20 ms);
3. enforces the deadline policy on the verdicts (:class:`~daemon.loop.policy.MissPolicy`:
   misses in a row, or a ratio over a window), and watches for faults: a node's liveliness token
   gone, a node hung (its outputs stopped while its token stayed: the first silent node of the
   chain is named), a fault event, a failed recorder, a stop request (Ctrl-C, SIGTERM);
4. beats: its Status a few times per hang limit, so that the numerical node safe-stops the rig
   when the supervisor itself hangs;
5. at the end of the run, an abort or a fault, commands a safe stop (actuator to neutral, current
   to zero), waits for the nodes to report it done, then commands a shutdown.

Every frame of the run is sealed with its key (:mod:`messages.auth`): what the supervisor sends
carries the MAC, what it receives without a good one is refused (``BAD_MAC``) and counted. It
also watches the command key: a command without the run's MAC is a stranger's, which every node
refuses; the supervisor names it as such in the event log, and the run goes on.

The messages arrive on Zenoh subscriber threads, and the loop's outputs on the udp link's
reader thread when ``loop.link`` gives one (:mod:`daemon.transport.link`): handlers that only
decode and store with their arrival time; the main thread wakes every millisecond to close
steps and check.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from daemon.errors import ExitCode
from daemon.log.live import publish_records
from daemon.loop.cpu import CpuShare, cpu_times, share_between
from daemon.loop.policy import MissCauses, MissPolicy
from daemon.loop.rt import RtPlan, apply_rt, freeze_gc, plan_rt, thaw_gc
from daemon.transport.session import open_session, set_runtime_env, zenoh_config
from messages.codes import (
    REASON_TEXT,
    CommandAction,
    LifecycleState,
    NodeId,
    Reason,
    RigFlags,
    Severity,
)
from messages.definitions import (
    Command,
    ControllerOutput,
    Event,
    Message,
    NumericalOutput,
    RigOutput,
    Status,
)
from messages.keys import CONTROLLER, LOOP_NODES, NUMERICAL, RIG, SUPERVISOR, Keys
from messages.records import EventRecord, StatusRecord, StepRecord, step_record
from messages.wire import Decoded, Decoder, DecodeStats, Encoder, Rejection, RejectReason

if TYPE_CHECKING:
    from daemon.config.root import RthsConfig
    from daemon.log.recorder import Recorder
    from daemon.transport.link import Link

__all__ = ["Peaks", "RunOutcome", "StopFlags", "Supervisor", "verdict"]

_ABORT_REASONS = (Reason.DEADLINE_CONSECUTIVE, Reason.DEADLINE_RATIO)
_FAULT_SEVERITIES = (Severity.FAULT, Severity.INTERLOCK)
_WAKE_S = 0.001
"""The main thread's period (s): steps are closed and faults checked this often."""
_WAKE_NS = round(_WAKE_S * 1e9)
_AHEAD = 2
"""Steps an output may be ahead of the latest NumericalOutput seen (-)."""
_HORIZON_MAX_NS = 250_000_000
"""The longest a step's record waits for an output once the clock has sent its last step (ns)."""
_FAULT_GRACE_NS = 20_000_000
"""After a fault or a stop, how long the steps the clock started wait for their outputs still
on the way before they are recorded with what came (ns)."""
_STALE_NS = 5_000_000
"""A main-thread wake this much later than its period after the one before (ns) means the
supervisor itself was not running: what it has received may lag what was sent."""
_SETTLE_NS = 20_000_000
"""After such a wake, how long the supervisor runs on time before it judges silence (ns), at
least: after a longer stall, as long as the stall, up to the hang limit (its threads may take
that long to hand it what queued meanwhile on each link)."""


class StopFlags:
    """Set by signal handlers (and nothing else): the supervisor polls them every wake-up."""

    __slots__ = ("force_exit", "reason", "should_exit")

    def __init__(self) -> None:
        self.should_exit = False
        self.force_exit = False
        self.reason = Reason.NONE


@dataclass
class RunOutcome:
    """How a run went: the verdict, counts, latencies and peaks the summary shows."""

    run_id: str
    reason: Reason = Reason.NONE
    exit_code: ExitCode = ExitCode.OK
    message: str = ""
    fault_node: str | None = None
    steps_planned: int = 0
    steps_ticked: int = 0
    """Steps run and recorded."""
    steps_on_time: int = 0
    misses: int = 0
    """Steps whose force missed its deadline (StepRecord.deadline_miss)."""
    skipped_slots: int = 0
    """Clock slots that passed without a step (the numerical node woke a period late)."""
    max_consecutive_misses: int = 0
    late_arrivals: int = 0
    """Outputs that came after their step was recorded (more than the hang limit late)."""
    missing_outputs: int = 0
    """Outputs of recorded steps that never came."""
    wall_s: float = 0.0
    startup_s: float = 0.0
    rate_hz: float = 0.0
    miss_budget: float = 0.0
    latency_us: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wake_late_us: np.ndarray = field(default_factory=lambda: np.zeros(0))
    peaks: dict[str, float] = field(default_factory=dict)
    ats: tuple[float, float, float] | None = None
    rt: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    manifests: dict[str, Any] = field(default_factory=dict)
    rejected: dict[str, dict[str, Any]] = field(default_factory=dict)
    node_states: dict[str, str] = field(default_factory=dict)
    safe_stop_s: float | None = None
    stop_mono_ns: int | None = None
    """When the supervisor commanded the safe stop (``time.monotonic_ns()``)."""
    cpu: CpuShare | None = None
    """The machine's busy and stolen CPU shares while the clock ran (None: not known)."""
    causes: dict[str, Any] = field(default_factory=dict)
    """The misses put down to the machine or the loop (:class:`MissCauses.as_dict`)."""
    rt_plan: dict[str, Any] | None = None
    """What ``rt.profile`` made of [rt] here (:class:`~daemon.loop.rt.RtPlan.as_dict`)."""

    @property
    def miss_ratio(self) -> float:
        """(misses + skipped slots) / (steps + skipped slots) (-)."""
        total = self.steps_ticked + self.skipped_slots
        return (self.misses + self.skipped_slots) / total if total else 0.0

    @property
    def completed(self) -> bool:
        """The run reached its planned end with no abort and no fault."""
        return self.reason is Reason.COMPLETED

    @property
    def clean(self) -> bool:
        """Completed within the miss budget (``loop.miss_budget``)."""
        return self.completed and self.exit_code == ExitCode.OK


def verdict(out: RunOutcome) -> str:
    """``clean``, ``degraded`` (completed beyond the miss budget), or the reason the run ended."""
    if not out.completed:
        return out.reason.name
    return "clean" if out.exit_code == ExitCode.OK else "degraded"


_PEAK_NAMES = ("u_ss", "a_body", "v_body", "v_bogie", "x_m", "u_c", "f_ss", "current")


class Peaks:
    """The largest |value| of each of ``names`` over the step records seen."""

    __slots__ = ("names", "values")

    def __init__(self, names: tuple[str, ...] = _PEAK_NAMES) -> None:
        self.names = names
        self.values: dict[str, float] = dict.fromkeys(names, 0.0)

    def update(self, rec: StepRecord) -> None:
        values = self.values
        for name in self.names:
            v = getattr(rec, name)
            if v is not None and abs(v) > values[name]:
                values[name] = abs(v)


class _RunState:
    """What the supervisor keeps while it closes one run's steps."""

    def __init__(self, cfg: RthsConfig, n: int) -> None:
        self.n = n
        self.period_ns = round(cfg.tick_period * 1e9)
        self.deadline_ns = round(cfg.deadline * 1e9)
        self.hang_ns = cfg.loop.hang_limit * self.period_ns
        self.horizon_ns = min(self.hang_ns, _HORIZON_MAX_NS)
        """How long a step's record waits for an output once the clock has sent its last step
        (ns): a node's last outputs may never come, its safe stop can reach it first. Before
        that, a record waits up to the hang limit (``hang_ns``). Either is counted only while
        the supervisor runs on time."""
        window = max(1, round(cfg.loop.ratio_window_s / cfg.tick_period))
        self.policy = MissPolicy(cfg.loop.abort_consecutive, cfg.loop.abort_ratio, window)
        self.causes = MissCauses(self.period_ns / 1e3)
        self.latency_us = np.full(n, np.nan)
        self.wake_us = np.full(n, np.nan)
        self.peaks = Peaks()
        self.next = 0
        """The next step to close."""
        self.on_time = 0
        self.misses = 0
        self.skipped = 0
        self.missing = 0
        self.last_good = 0.0
        self.last_slot_ns = 0
        self.last_ats: tuple[float, float, float] | None = None


def _sent(stored: tuple[Decoded, int] | None) -> tuple[int, Message] | None:
    """(send_ns, msg) of a stored ``(decoded, received_ns)``, or None."""
    if stored is None:
        return None
    return stored[0].header.send_ns, stored[0].msg


class Supervisor:
    """The supervisor of one run (see the module docstring).

    Parameters
    ----------
    cfg
        The run's configuration.
    run_id
        The run's id.
    listen
        The supervisor's listen endpoints (ports resolved).
    recorder
        A started :class:`~daemon.log.recorder.Recorder`, or None for no log.
    progress
        Called as ``progress(steps_done, steps_planned)`` a few times a second.
    children_ok
        Called about every 100 ms; returns ``(node, description)`` of a dead child process, or
        None.
    link
        The supervisor's end of the udp link (``cfg.loop_link`` "udp"), or None: the loop's
        outputs come over Zenoh.
    key
        The run's key (:mod:`daemon.transport.runkey`), the nodes' too.
    """

    def __init__(
        self,
        cfg: RthsConfig,
        run_id: str,
        listen: list[str],
        recorder: Recorder | None = None,
        progress: Callable[[int, int], None] | None = None,
        children_ok: Callable[[], tuple[str, str] | None] | None = None,
        link: Link | None = None,
        rt_plan: RtPlan | None = None,
        *,
        key: bytes,
    ) -> None:
        self.cfg = cfg
        self.link = link
        self.rt_plan = rt_plan
        self._link_open = link is not None
        self._link_token = secrets.token_bytes(16)
        self._link_logged = -10.0
        self.run_id = run_id
        self.keys = Keys(run_id)
        self.listen = listen
        self.recorder = recorder
        self.progress = progress
        self.children_ok = children_ok
        self.log = logging.getLogger("rths.supervisor")
        self.encoder = Encoder(run_id, key)
        self.stats = DecodeStats()
        """The supervisor's own rejections of what it received."""
        outputs = {NUMERICAL: NumericalOutput, CONTROLLER: ControllerOutput, RIG: RigOutput}
        self._dec = {n: Decoder(run_id, (cls,), self.stats, key) for n, cls in outputs.items()}
        self._dec["event"] = Decoder(run_id, (Event,), self.stats, key)
        self._dec["status"] = Decoder(run_id, (Status,), self.stats, key)
        self._dec["command"] = Decoder(run_id, (Command,), self.stats, key)
        self._strangers = 0
        """Commands refused on the command key (a stranger's: no MAC of the run)."""
        self._stranger_logged = -10.0
        self._store: dict[str, dict[int, tuple[Decoded, int]]] = {n: {} for n in LOOP_NODES}
        self._seen: dict[str, int] = dict.fromkeys(LOOP_NODES, -1)
        """Latest step each node's output arrived for, on time or late."""
        self._seen_ns: dict[str, int] = dict.fromkeys(LOOP_NODES, 0)
        """When that output arrived (ns)."""
        self._closed_below = 0
        self._late = 0
        self._alive: set[str] = set()
        self._states: dict[str, LifecycleState] = {}
        self._node_rejected: dict[str, int] = {}
        self._reject_reasons: dict[str, list[str]] = {}
        """Node → the reasons its decoder gave (its MALFORMED_INPUT events), first met first."""
        self._fault: tuple[Reason, str, str] | None = None
        self._watchdog: tuple[str, str] | None = None
        """The first node whose watchdog safe-stopped the rig, and what it said."""
        self._lock = threading.Lock()
        self._start_ns = 0
        self._stopping = False
        """The run has ended (or is ending): the rig's outputs are its safe stop's."""
        self._node_reported = False
        """A node reported a fault of its own (an event of FAULT or INTERLOCK severity)."""
        self._unconfirmed: str | None = None
        """A node's report that its safe stop was not confirmed by the rig's measurements."""
        self._clock_end: int | None = None
        """Steps the clock output before it ended the run itself (its COMPLETED event): fewer
        than planned when its numerical substructure ends first (rths site: the client's DIE)."""
        self._beat_ns = 0
        """When the main thread last put its beat (ns)."""
        self._stall: tuple[int, int] | None = None
        """The latest span (ns, ns) the main thread did not run and beat for longer than the hang
        limit: the clock may have stopped the rig on the missing beat."""
        self._beat_lost: tuple[str, float] | None = None
        """A node's report that the supervisor's beat stopped: (node, silence in ms)."""

    # -- callbacks (Zenoh threads: decode, store, flag; no Zenoh calls) -------------------------
    def _output_cb(self, kind: str) -> Callable[[Any], None]:
        on_data = self._output_data(kind)

        def cb(sample: Any) -> None:
            on_data(sample.payload.to_bytes())

        return cb

    def _link_reader(self, link: Link) -> None:
        """The udp link's thread: each node's output to its handler; the rest is rejected."""
        handlers = {kind: self._output_data(kind) for kind in self._store}
        recv, token = link.recv, self._link_token
        while True:
            try:
                data, sender = recv()
            except OSError:
                return
            handler = handlers.get(sender) if sender is not None else None
            if handler is not None:
                if self._link_open:  # after the run, the safe stop's outputs are no steps
                    handler(data)
            elif sender is None and data == token:
                return
            else:
                host, port = link.last_addr
                rej = Rejection(RejectReason.UNKNOWN_SENDER, f"from {host}:{port}")
                self.stats.add(rej)
                now = time.monotonic()
                if now - self._link_logged >= 1.0:
                    self._link_logged = now
                    self.log.warning(
                        "rejected a datagram on the udp link: %s, no process of the run", rej
                    )

    def _output_data(self, kind: str) -> Callable[[bytes], None]:
        dec = self._dec[kind].decode
        store = self._store[kind]
        seen, seen_ns = self._seen, self._seen_ns
        mono = time.monotonic_ns

        # The clock's own outputs come in order: one beyond the next is not of this run
        # (rejected, FUTURE_STEP). The others' outputs of step k follow NumericalOutput(k), but
        # on other links, which the supervisor's threads may read later than this one: they
        # may be ahead of the latest NumericalOutput seen by as much as a stalled read lags,
        # at most a hang limit. A past step is a late arrival.
        ahead = _AHEAD if kind == NUMERICAL else max(_AHEAD, self.cfg.loop.hang_limit)

        def on_data(data: bytes) -> None:
            t = mono()
            if self._stopping and kind == RIG:
                return  # the rig's safe-stop ramp on its own clock: not steps of the run
            res = dec(data, None, seen[NUMERICAL] + ahead if kind != RIG else None)
            if kind == RIG and isinstance(res, Decoded):
                if res.msg.flags & RigFlags.SAFE_STOP:  # type: ignore[attr-defined]
                    return  # a safe-stop ramp's output (the clock ended the run): not a step
                if res.header.step > seen[NUMERICAL] + ahead:
                    self.stats.add(Rejection(RejectReason.FUTURE_STEP, "ahead of the clock"))
                    return
            if isinstance(res, Decoded):
                k = res.header.step
                if k > seen[kind]:  # the node is alive, late or not (hang detection)
                    seen[kind], seen_ns[kind] = k, t
                if k < self._closed_below:
                    self._late += 1  # its step was recorded without it
                else:
                    store[k] = (res, t)

        return on_data

    def _on_alive(self, sample: Any) -> None:
        import zenoh

        node = self.keys.node_of(str(sample.key_expr))
        if node is None or node == SUPERVISOR:
            return
        if sample.kind == zenoh.SampleKind.PUT:
            self._alive.add(node)
            self._note(Severity.INFO, Reason.NONE, node, f"node {node} is up")
        else:
            self._alive.discard(node)
            if node in LOOP_NODES:
                self._set_fault(Reason.NODE_VANISHED, node, f"node {node} vanished")

    def _on_command(self, sample: Any) -> None:
        """A frame on the command key: the supervisor's and the nodes' pass; a stranger's is
        named in the event log (the first, then at most one a second) and ignored, as every
        node ignores it."""
        res = self._dec["command"].decode(sample.payload.to_bytes())
        if isinstance(res, Decoded):
            return
        self._strangers += 1
        now = time.monotonic()
        if now - self._stranger_logged >= 1.0:
            self._stranger_logged = now
            self._note(
                Severity.WARNING,
                Reason.NONE,
                SUPERVISOR,
                f"a command from a stranger on {sample.key_expr} was refused ({res}) and "
                f"ignored: not from a process of this run ({self._strangers} so far)",
                None,
                float(self._strangers),
            )

    def _on_event(self, sample: Any) -> None:
        res = self._dec["event"].decode(sample.payload.to_bytes())
        if not isinstance(res, Decoded):
            return
        ev: Event = res.msg  # type: ignore[assignment]
        node = self.keys.node_of(str(sample.key_expr)) or ev.node.name.lower()
        text = f"{node}: {ev.message or REASON_TEXT.get(ev.reason, ev.reason.name)}"
        self._note(ev.severity, ev.reason, node, text, res.header.step, ev.value)
        if node == NUMERICAL and ev.reason is Reason.COMPLETED:
            self._clock_end = int(ev.value)
        if ev.reason is Reason.SUPERVISOR_STALLED:  # the clock stopped the rig on its beat
            self._beat_lost = (node, ev.value)
            self._set_fault(
                Reason.SUPERVISOR_STALLED,
                SUPERVISOR,
                f"supervisor stalled: its beat did not reach the {node} node for "
                f"{ev.value:.0f} ms, which safe-stopped the rig",
            )
        elif ev.reason is Reason.SAFE_STOP_UNCONFIRMED:
            self._unconfirmed = text  # the stop's own fault, judged when the stop is over
        elif ev.severity in _FAULT_SEVERITIES:
            self._node_reported = True
            self._set_fault(ev.reason, node, text)
        elif ev.reason is Reason.NODE_HUNG and self._watchdog is None:
            self._watchdog = (node, text)  # a node's watchdog safe-stopped the rig
        elif ev.reason is Reason.MALFORMED_INPUT:  # value: the node decoder's RejectReason
            with contextlib.suppress(ValueError):
                name = RejectReason(int(ev.value)).name
                seen = self._reject_reasons.setdefault(node, [])
                if name not in seen:
                    seen.append(name)

    def _on_status(self, sample: Any) -> None:
        res = self._dec["status"].decode(sample.payload.to_bytes())
        if not isinstance(res, Decoded):
            return
        st: Status = res.msg  # type: ignore[assignment]
        node = self.keys.node_of(str(sample.key_expr)) or st.node.name.lower()
        if node == SUPERVISOR:
            return
        self._states[node] = st.state
        self._node_rejected[node] = st.rejected
        if self.recorder is not None:
            rec = StatusRecord(
                mono_ns=time.monotonic_ns(),
                node=node,
                state=st.state.name,
                steps=st.steps,
                rejected=st.rejected,
                by_reason={},
                compute_max_us=st.compute_max_us,
            )
            self.recorder.add_status(rec)

    def _set_fault(self, reason: Reason, node: str, text: str) -> None:
        with self._lock:
            if self._fault is None:
                self._fault = (reason, node, text)

    def _note(
        self,
        severity: Severity,
        reason: Reason,
        node: str,
        message: str,
        step: int | None = None,
        value: float | None = None,
    ) -> None:
        if severity >= Severity.WARNING:  # the code a log search or a lab's tooling looks for
            self.log.warning("%s [%s %s]", message, severity.name, reason.name)
        else:
            self.log.info("%s", message)
        if self.recorder is not None:
            self.recorder.add_event(
                EventRecord(
                    mono_ns=time.monotonic_ns(),
                    node=node,
                    severity=severity.name,
                    reason=reason.name,
                    code=int(reason),
                    message=message,
                    step=step,
                    value=value,
                )
            )

    # -- the run --------------------------------------------------------------------------------
    def run(self, stop: StopFlags) -> RunOutcome:
        """Wait for the nodes, start the clock, close the steps, stop safely; the outcome."""
        cfg = self.cfg
        set_runtime_env(cfg.zenoh)
        conf = zenoh_config(cfg.zenoh, self.listen, ())
        out = RunOutcome(self.run_id, rate_hz=1.0 / cfg.tick_period)
        out.miss_budget = cfg.loop.miss_budget
        t_start = time.monotonic()
        publish = self.recorder if cfg.record.publish else None
        with open_session(conf) as session, publish_records(publish, session, self.keys):
            keys = self.keys
            live = session.liveliness()
            token = live.declare_token(keys.alive(SUPERVISOR))
            live.declare_subscriber(keys.alive_all, self._on_alive, history=True)
            session.declare_subscriber(keys.events_all, self._on_event)
            session.declare_subscriber(keys.status_all, self._on_status)
            session.declare_subscriber(keys.command, self._on_command)
            link = self.link
            outs = []
            if link is None:
                outs = [
                    session.declare_subscriber(keys.output(kind), self._output_cb(kind))
                    for kind in self._store
                ]
            else:
                reader = threading.Thread(target=self._link_reader, args=(link,), daemon=True)
                reader.start()
            cmd_pub = session.declare_publisher(keys.command)
            beat_pub = session.declare_publisher(keys.status(SUPERVISOR))
            try:
                if not self._wait_for_nodes(stop, out):
                    self._note(Severity.FAULT, out.reason, SUPERVISOR, out.message)
                    return out
                out.startup_s = time.monotonic() - t_start
                self._collect_info(session, out)
                plan = self.rt_plan or plan_rt(cfg.rt)
                out.rt_plan = plan.as_dict()
                self.log.info("rt profile %s; %s", plan.describe(), plan.bound)
                out.rt[SUPERVISOR] = [s.as_dict() for s in apply_rt(plan.config, SUPERVISOR)]
                out.rt[SUPERVISOR].append(freeze_gc(plan.config).as_dict())
                self._record_rt(out)
                t_loop = time.monotonic()
                cpu0 = cpu_times()
                self._watch(cmd_pub, beat_pub, stop, out)
                out.wall_s = time.monotonic() - t_loop
                out.cpu = share_between(cpu0, cpu_times())
            finally:
                for sub in outs:  # the safe stop's outputs are not steps of the run
                    sub.undeclare()
                self._link_open = False
                thaw_gc()
                self._stop_nodes(cmd_pub, stop, out)
                token.undeclare()
                if link is not None:
                    self._close_link(link)
        return out

    @property
    def hung(self) -> str | None:
        """The node this supervisor found hung (the run's fault), else None."""
        fault = self._fault
        return fault[1] if fault is not None and fault[0] is Reason.NODE_HUNG else None

    def _close_link(self, link: Link) -> None:
        """Stop the link's reader, close the sockets; what the kernel dropped is an event."""
        dropped = link.shut(self._link_token)
        if dropped:
            self._note(
                Severity.WARNING,
                Reason.NONE,
                SUPERVISOR,
                f"the udp link dropped {dropped} datagrams sent to the supervisor (its receive "
                "buffer was full): their outputs are missing from their steps' records",
                None,
                float(dropped),
            )

    def _wait_for_nodes(self, stop: StopFlags, out: RunOutcome) -> bool:
        cfg = self.cfg
        deadline = time.monotonic() + cfg.loop.startup_timeout_s
        next_child = 0.0
        while True:
            if self._alive >= set(LOOP_NODES):
                return True
            now = time.monotonic()
            if stop.should_exit:
                out.reason = stop.reason
                out.exit_code = ExitCode.INTERRUPTED
                out.message = "interrupted while waiting for the nodes"
                return False
            if self._fault is not None and self._fault[0] is not Reason.NODE_VANISHED:
                reason, node, text = self._fault
                out.reason, out.fault_node = reason, node
                out.exit_code = ExitCode.STARTUP_FAILURE
                out.message = f"startup failed: {text}"
                return False
            if self.children_ok is not None and now >= next_child:
                next_child = now + 0.1
                dead = self.children_ok()
                if dead is not None:
                    out.reason = Reason.STARTUP_FAILED
                    out.exit_code = ExitCode.STARTUP_FAILURE
                    out.fault_node = dead[0]
                    out.message = f"startup failed: {dead[1]}"
                    return False
            if now > deadline:
                missing = sorted(set(LOOP_NODES) - self._alive)
                out.reason = Reason.STARTUP_TIMEOUT
                out.exit_code = ExitCode.STARTUP_FAILURE
                out.message = (
                    f"not every node came up within {cfg.loop.startup_timeout_s:g} s: "
                    f"missing {', '.join(missing)}"
                )
                return False
            time.sleep(0.01)

    def _collect_info(self, session: Any, out: RunOutcome) -> None:
        try:
            import zenoh

            replies = session.get(self.keys.info_all, target=zenoh.QueryTarget.ALL, timeout=2.0)
            for reply in replies:
                if reply.ok is None:
                    continue
                info = json.loads(reply.ok.payload.to_bytes())
                node = str(info.get("node"))
                out.rt[node] = info.get("rt", [])
                out.manifests[node] = info.get("manifest", {})
        except Exception as exc:  # informational only
            self.log.warning("could not query the nodes' info: %s", exc)

    def _record_rt(self, out: RunOutcome) -> None:
        if self.recorder is None:
            return
        from messages.records import META_RT

        flat: dict[str, Any] = {}
        for node, settings in out.rt.items():
            for s in settings:
                flat[f"{node}.{s['name']}"] = {
                    "requested": s["requested"],
                    "applied": s["applied"],
                    "detail": s["detail"],
                }
        self.recorder.add_metadata(META_RT, flat)
        num = out.manifests.get(NUMERICAL)
        if num is not None:
            from daemon.log.recorder import Attachment
            from messages.records import ATTACH_MANIFEST

            data = num.get("model_json")
            payload = data.encode() if isinstance(data, str) else json.dumps(num).encode()
            self.recorder.add_attachment(Attachment(ATTACH_MANIFEST, payload))

    def _watch(self, cmd_pub: Any, beat_pub: Any, stop: StopFlags, out: RunOutcome) -> None:
        """START the clock, then close the steps as they come until the run ends or stops."""
        cfg = self.cfg
        n = max(1, round(cfg.loop.duration_s / cfg.step_dt))
        out.steps_planned = n
        run = _RunState(cfg, n)
        mono = time.monotonic_ns
        beat_ns = max(run.period_ns, min(10_000_000, run.hang_ns // 5))
        progress_ns = 250_000_000
        child_ns = 100_000_000
        next_beat = next_progress = next_child = 0
        self._start_ns = mono()
        cmd_pub.put(self.encoder.encode(Command(CommandAction.START, Reason.NONE, 0.0), 0))
        reason: Reason | None = None
        prev = stalled = self._beat_ns = mono()
        settle = _SETTLE_NS
        while run.next < run.n:
            end = self._clock_end
            if end is not None and end < run.n:
                run.n = out.steps_planned = max(end, run.next)
                continue
            now = mono()
            # woken late, the supervisor was not running (a stop may come anywhere in a turn of
            # this loop, so the turns are timed top to top): its subscribers may not yet have
            # handed it what arrived meanwhile, so it judges no silence until it has run on time
            # for a while
            if now - prev >= _WAKE_NS + _STALE_NS:
                stalled = now
                settle = min(max(_SETTLE_NS, now - prev), max(_SETTLE_NS, run.hang_ns))
            if now - self._beat_ns > run.hang_ns:  # longer than the clock waits for a beat
                self._stall = (self._beat_ns, now)
            prev = now
            on_time = now - stalled > settle
            reason = self._close_ready(run, now if on_time else None, force=False)
            if run.next >= run.n:
                break
            reason = reason or self._stop_reason(stop, now >= next_child)
            if on_time:
                reason = reason or self._hung(run, now)
            if now >= next_child:
                next_child = now + child_ns
            if reason is not None:
                break
            if now >= next_beat:
                next_beat = now + beat_ns
                beat = Status(NodeId.SUPERVISOR, LifecycleState.ACTIVE, run.next, 0, 0.0)
                beat_pub.put(self.encoder.encode(beat, run.next))
                self._beat_ns = now
            if self.progress is not None and now >= next_progress:
                next_progress = now + progress_ns
                self.progress(run.next, run.n)
            time.sleep(_WAKE_S)
        if reason is not None:  # record what came of the steps already started
            # a node that reported its own fault has stopped its part; the outputs it and the
            # others sent before the report may still be on their way (another channel, a
            # reader thread not yet run): the steps they complete are waited for, briefly,
            # before the rest is recorded with what came (a fault the supervisor found itself
            # is stopped at once)
            grace_end = mono() + (_FAULT_GRACE_NS if self._node_reported else 0)
            while run.next <= self._seen[NUMERICAL] and mono() < grace_end:
                self._close_ready(run, None, force=False)
                time.sleep(_WAKE_S)
            self._stopping = True
            self._close_ready(run, mono(), force=True)
        if self.progress is not None:
            self.progress(run.next, run.n)
        self._fill(out, run)
        self._verdict(out, reason, run.policy)

    def _fill(self, out: RunOutcome, run: _RunState) -> None:
        out.steps_ticked = run.next
        out.steps_on_time = run.on_time
        out.misses = run.misses
        out.skipped_slots = run.skipped
        out.max_consecutive_misses = run.policy.max_consecutive
        out.late_arrivals = self._late
        out.missing_outputs = run.missing
        out.latency_us = run.latency_us[: run.next]
        out.wake_late_us = run.wake_us[: run.next]
        out.peaks = run.peaks.values
        out.ats = run.last_ats
        run.causes.finish()
        out.causes = run.causes.as_dict()

    def _stop_reason(self, stop: StopFlags, check_children: bool) -> Reason | None:
        """A fault reported, the recorder failed, a stop asked for, or a child process gone."""
        if self._fault is not None:
            return self._fault[0]
        rec = self.recorder
        if rec is not None and rec.error is not None:
            self._set_fault(Reason.RECORDER_ERROR, SUPERVISOR, f"recorder: {rec.error}")
            return Reason.RECORDER_ERROR
        if stop.should_exit:
            return stop.reason
        if check_children and self.children_ok is not None:
            dead = self.children_ok()
            if dead is not None:
                self._set_fault(Reason.NODE_VANISHED, dead[0], dead[1])
                return Reason.NODE_VANISHED
        return None

    def _close_ready(self, run: _RunState, now: int | None, force: bool) -> Reason | None:
        """Close every step whose outputs are in or lost, or whose wait is over; an abort reason.

        ``now`` None: judge no wait over (the supervisor woke late). An output of step j is
        lost once its node's output of a later step has come (one publisher's messages arrive
        in order).
        """
        reason: Reason | None = None
        store, seen = self._store, self._seen
        # the clock's outputs always come while it runs, and the others' follow theirs: until
        # its last step is in, a missing output is late, and is waited for up to the hang limit
        wait_ns = run.horizon_ns if seen[NUMERICAL] >= run.n - 1 else run.hang_ns
        while run.next < run.n:
            j = run.next
            num = store[NUMERICAL].get(j)
            if force and num is None and seen[NUMERICAL] < j:
                break  # a step the clock never started
            last = j == run.n - 1
            ready = (
                (num is not None or seen[NUMERICAL] > j)
                and (j in store[CONTROLLER] or seen[CONTROLLER] > j)
                and (j in store[RIG] or seen[RIG] > j)
                and (last or j + 1 in store[NUMERICAL] or seen[NUMERICAL] > j + 1)
            )
            if not (
                ready or force or (now is not None and now > self._reference_ns(run, j) + wait_ns)
            ):
                break
            verdict = self._close(run, j)  # always: the step is recorded whatever came first
            reason = reason or verdict
        return reason

    def _reference_ns(self, run: _RunState, j: int) -> int:
        """When step j's outputs began to be due: NumericalOutput(j)'s arrival, or estimated."""
        num = self._store[NUMERICAL].get(j)
        if num is not None:
            return num[1]
        k, t = self._seen[NUMERICAL], self._seen_ns[NUMERICAL]
        if k < 0:
            return self._start_ns + (j + 1) * run.period_ns
        return t + (j - k) * run.period_ns

    def _close(self, run: _RunState, j: int) -> Reason | None:
        """Record step j with every output that came; its verdict into the policy."""
        got = {name: store.pop(j, None) for name, store in self._store.items()}
        self._closed_below = j + 1
        run.next = j + 1
        num, rig = got[NUMERICAL], got[RIG]
        nxt = self._store[NUMERICAL].get(j + 1)
        verdict = None
        wake_us, skipped = None, 0
        if num is not None:
            m: NumericalOutput = num[0].msg  # type: ignore[assignment]
            run.last_slot_ns = m.slot_ns
            run.wake_us[j] = wake_us = m.wake_late_us
            run.skipped += m.skipped
            skipped = m.skipped
            for _ in range(m.skipped):
                v = run.policy.record(True)
                verdict = verdict or v
            slot_ns = m.slot_ns
        else:
            slot_ns = run.last_slot_ns + run.period_ns
            run.last_slot_ns = slot_ns
        rig_ns = None if rig is None else rig[1]
        force_us = None
        if nxt is not None:  # the numerical node's own verdict on this step's force
            after: NumericalOutput = nxt[0].msg  # type: ignore[assignment]
            miss = bool(after.held)
            f_applied = after.f_ss
            force_us = None if miss else after.f_latency_us
        else:  # the last step, or the next output lost: judged on what reached the supervisor,
            # against the slot's start on the link (one machine, one clock), else against
            # NumericalOutput(j)'s arrival (a node's clock may be another machine's)
            ref = num[1] if num is not None and self.link is None else slot_ns
            miss = rig_ns is None or rig_ns - ref > run.deadline_ns
            f_applied = run.last_good if miss else rig[0].msg.f_ss  # type: ignore[union-attr]
        if not miss:
            run.last_good = f_applied
            run.on_time += 1
        else:
            run.misses += 1
        v = run.policy.record(miss)
        verdict = verdict or v
        run.causes.add(miss, wake_us, skipped, run.deadline_ns / 1e3)
        lat = (
            force_us
            if force_us is not None
            else (None if rig_ns is None else (rig_ns - slot_ns) / 1e3)
        )
        if lat is not None:
            run.latency_us[j] = lat
        missing = [name for name in LOOP_NODES if got[name] is None]
        run.missing += len(missing)
        rec = step_record(
            step=j,
            t=j * self.cfg.step_dt,
            tick_ns=int(slot_ns),
            deadline_miss=miss,
            consecutive_misses=run.policy.consecutive,
            f_ss_applied=f_applied,
            numerical=_sent(num),
            controller=_sent(got[CONTROLLER]),
            rig=_sent(rig),
            rig_received_ns=rig_ns,
            force_latency_us=force_us,
            deadline_us=run.deadline_ns / 1e3,
            missing=missing,
        )
        run.peaks.update(rec)
        if rec.a0 is not None:
            run.last_ats = (rec.a0, rec.a1, rec.a2)  # type: ignore[assignment]
        if self.recorder is not None:
            self.recorder.add_step(rec)
        return verdict

    def _hung(self, run: _RunState, now: int) -> Reason | None:
        """A hang: the clock silent, or a node after it behind and silent, its token staying.

        The numerical node is the clock: it hangs when its outputs stop for the hang limit. A
        node after it hangs when its latest output lags the clock's by ``hang_steps``, or by
        more than a step while it has been silent for the hang limit (a loaded clock may take
        fewer steps than its slots, and a node's watchdog stops the clock a hang limit after
        the hung node's last output). Who is named follows the chain numerical → controller →
        rig and the last step each output: a hung node's successors stop at its step (or one
        before, a send cut short), its predecessors go on, so the first of the chain within a
        step of the lowest is the hung one. The supervisor's own stall comes first: when the
        silence began during a stall of the supervisor's longer than the hang limit, or within a
        hang limit after it, the clock stopped the rig on its missing beat (:attr:`_stall`).
        """
        hang = self.cfg.loop.hang_limit
        seen, seen_ns = self._seen, self._seen_ns
        t0 = self._start_ns + run.period_ns
        k_clock = seen[NUMERICAL]
        quiet = {name: now - (seen_ns[name] if seen[name] >= 0 else t0) for name in LOOP_NODES}
        clock_silent = k_clock < run.n - 1 and quiet[NUMERICAL] > run.hang_ns
        behind = {name: k_clock - seen[name] for name in (CONTROLLER, RIG)}
        going = k_clock < run.n - 1  # after the clock's last step, a stop may cut outputs short
        lagging = {
            name: g >= hang or (going and g > 1 and quiet[name] > run.hang_ns)
            for name, g in behind.items()
        }
        if not (clock_silent or any(lagging.values())):
            return None
        silent = [name for name in LOOP_NODES if quiet[name] > run.hang_ns]
        began = now - max((quiet[name] for name in silent), default=0)
        stall = self._stall
        if silent and stall is not None and stall[0] - _SETTLE_NS <= began < stall[1] + run.hang_ns:
            gap_ms = (stall[1] - stall[0]) / 1e6
            self._set_fault(
                Reason.SUPERVISOR_STALLED,
                SUPERVISOR,
                f"supervisor stalled: not scheduled for {gap_ms:.0f} ms, longer than the clock "
                "waits for its beat; the nodes stopped the rig",
            )
            return Reason.SUPERVISOR_STALLED
        low = min(seen.values())
        suspects = {NUMERICAL: clock_silent, **lagging}
        name = next(
            (n for n in LOOP_NODES if suspects[n] and seen[n] <= low + 1),
            next(n for n in LOOP_NODES if seen[n] == low),
        )
        quiet_ms = quiet[name] / 1e6
        if name == NUMERICAL:
            text = f"node {name} hung: no output for {quiet_ms:.0f} ms while its token stayed"
        else:
            gap = behind[name]
            ms = gap * self.cfg.tick_period * 1e3
            text = (
                f"node {name} hung: {gap} steps ({ms:.0f} ms) behind the clock, no output for "
                f"{quiet_ms:.0f} ms, while its token stayed"
            )
        self._set_fault(Reason.NODE_HUNG, name, text)
        return Reason.NODE_HUNG

    def _verdict(self, out: RunOutcome, reason: Reason | None, policy: MissPolicy) -> None:
        cfg = self.cfg
        if self._watchdog is not None and (reason is None or reason in _ABORT_REASONS):
            # a node's watchdog stopped the rig and this process saw no hang of its own (it was
            # the one stalled, or a node came back in time): the misses after the stop, or a
            # run that went on to its end, follow from that stop, which is the outcome
            reason = Reason.NODE_HUNG
            self._set_fault(reason, *self._watchdog)
        if reason is None:
            out.reason = Reason.COMPLETED
            budget = cfg.loop.miss_budget
            figures = (
                f"{out.misses} deadline miss(es), {out.skipped_slots} skipped slot(s): "
                f"{out.miss_ratio:.3%} (budget {budget:.3%})"
            )
            if out.miss_ratio <= budget:
                out.exit_code = ExitCode.OK
                out.message = f"completed {out.steps_ticked} steps, clean; {figures}"
            else:
                out.exit_code = ExitCode.DEGRADED
                out.message = f"completed {out.steps_ticked} steps, degraded; {figures}"
        elif reason in _ABORT_REASONS:
            out.reason, out.exit_code = reason, ExitCode.ABORTED
            # the figure when the policy tripped: steps closed after it may have changed it
            figure = policy.tripped[1] if policy.tripped is not None else 0.0
            limits = f"the {cfg.stop_limits_kind} rig's limits, loop.stop_limits"
            if reason is Reason.DEADLINE_CONSECUTIVE:
                held_ms = cfg.loop.abort_consecutive * cfg.tick_period * 1e3
                detail = (
                    f"{figure:.0f} in a row (limit {cfg.loop.abort_consecutive}: "
                    f"{held_ms:,.0f} ms without a fresh force, {limits})"
                )
            else:
                detail = (
                    f"{figure:.1%} of the last {cfg.loop.ratio_window_s:g} s "
                    f"(limit {cfg.loop.abort_ratio:.1%}, {limits})"
                )
            out.message = f"aborted at step {out.steps_ticked}: deadline misses, {detail}"
        elif reason in (Reason.USER_INTERRUPT, Reason.TERMINATED):
            out.reason, out.exit_code = reason, ExitCode.INTERRUPTED
            out.message = f"stopped at step {out.steps_ticked}: {REASON_TEXT[reason]}"
        else:
            fault = self._fault
            out.reason, out.exit_code = reason, ExitCode.FAULT
            out.fault_node = None if fault is None else fault[1]
            text = REASON_TEXT.get(reason, reason.name) if fault is None else fault[2]
            stall = self._stall
            if reason is Reason.SUPERVISOR_STALLED and self._beat_lost is not None:
                text += (
                    f" (the supervisor was not scheduled for {(stall[1] - stall[0]) / 1e6:.0f} ms)"
                    if stall is not None
                    else " (the supervisor itself ran on time: its beat was held on the way)"
                )
            out.message = f"fault at step {out.steps_ticked}: {text}"
        sev = Severity.INFO if out.exit_code == ExitCode.OK else Severity.FAULT
        if out.exit_code == ExitCode.DEGRADED:
            sev = Severity.WARNING
        self._note(sev, out.reason, SUPERVISOR, out.message, out.steps_ticked)

    def _stop_nodes(self, cmd_pub: Any, stop: StopFlags, out: RunOutcome) -> None:
        """Safe stop, wait for it (bounded), then shut the nodes down."""
        cfg = self.cfg
        reason = out.reason if out.reason is not Reason.NONE else Reason.COMPLETED
        ramp = cfg.loop.safe_stop_ramp_s
        t0 = time.monotonic()
        k = self._closed_below
        out.stop_mono_ns = time.monotonic_ns()
        cmd_pub.put(self.encoder.encode(Command(CommandAction.SAFE_STOP, reason, ramp), k))
        hung = self.hung
        waiting = {n for n in (CONTROLLER, RIG) if n in self._alive and n != hung}
        deadline = t0 + ramp + 1.0
        while waiting and time.monotonic() < deadline and not stop.force_exit:
            waiting = {
                n
                for n in waiting
                if n in self._alive
                and self._states.get(n) not in (LifecycleState.STOPPED, LifecycleState.FAULT)
            }
            time.sleep(0.005)
        if not waiting and self._unconfirmed is not None:
            self._note(Severity.FAULT, Reason.SAFE_STOP_UNCONFIRMED, SUPERVISOR, self._unconfirmed)
            if out.exit_code in (ExitCode.OK, ExitCode.DEGRADED):
                out.reason, out.exit_code = Reason.SAFE_STOP_UNCONFIRMED, ExitCode.FAULT
                out.fault_node = RIG
                out.message = f"{out.message}; then {self._unconfirmed}"
        elif not waiting:
            out.safe_stop_s = time.monotonic() - t0
            unconfirmed = (
                f" ({hung} hung: not confirmed by it)" if hung in (CONTROLLER, RIG) else ""
            )
            self._note(
                Severity.INFO,
                reason,
                SUPERVISOR,
                f"safe stop done in {out.safe_stop_s:.2f} s{unconfirmed}",
            )
        else:
            self._note(
                Severity.WARNING,
                reason,
                SUPERVISOR,
                f"safe stop not confirmed by {', '.join(sorted(waiting))}",
            )
        cmd_pub.put(self.encoder.encode(Command(CommandAction.SHUTDOWN, reason, ramp), k))
        end = time.monotonic() + cfg.loop.shutdown_timeout_s
        gone = {hung} if hung is not None else set()  # a hung node does not leave by itself
        while self._alive - gone and time.monotonic() < end and not stop.force_exit:
            time.sleep(0.005)
        out.node_states = {n: s.name for n, s in self._states.items()}
        out.rejected = _rejections(self._node_rejected, self.stats, self._reject_reasons)
        if math.isnan(out.wall_s):
            out.wall_s = 0.0


def _rejections(
    by_node: dict[str, int], own: DecodeStats, reasons: dict[str, list[str]] | None = None
) -> dict[str, dict[str, Any]]:
    """Inputs rejected, under the process that rejected them (each node's own count, and the
    reasons it reported)."""
    reasons = reasons or {}
    out: dict[str, dict[str, Any]] = {
        node: {"rejected": n, "reasons": reasons.get(node, [])}
        for node, n in sorted(by_node.items())
        if n
    }
    if own.rejected():
        out[SUPERVISOR] = own.as_dict()
    return out
