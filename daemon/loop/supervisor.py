"""The supervisor: the run's clock, its deadline policy, its safe stop, and its log.

Per slot of the pacing grid (:class:`~daemon.loop.pacing.Pacer`) the supervisor closes the step
ticked in the previous slot, then ticks the next one:

1. close step k−1: it is on time if RigOutput(k−1) reached the supervisor within the deadline
   of Tick(k−1); otherwise it is a miss and the last good force is held
   (:class:`~daemon.loop.policy.ForceHold`); the verdict goes to the
   :class:`~daemon.loop.policy.MissPolicy` and a :class:`~messages.records.StepRecord` to the
   recorder's queue (never waiting on it);
2. check faults: a node's liveliness token gone, a node hung (no output at all for
   ``loop.hang_steps`` steps while its token stays: the first such node of the chain is named),
   a fault event from a node, a policy abort, a stop request (Ctrl-C, SIGTERM);
3. send Tick(k) carrying the force F_ss(k−1) the numerical step must use.

The messages of each step arrive on Zenoh subscriber threads (callbacks that only decode and
store); the main thread sleeps or spins between slots. On the end of the run, an abort or a
fault, the supervisor commands a safe stop (actuator to neutral, current to zero), waits for the
nodes to report it done, then commands a shutdown.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from daemon.errors import ExitCode
from daemon.log.live import publish_records
from daemon.loop.pacing import Pacer
from daemon.loop.policy import ForceHold, MissPolicy
from daemon.loop.rt import apply_rt, freeze_gc, thaw_gc
from daemon.transport.session import loop_publisher, open_session, set_runtime_env, zenoh_config
from messages.codes import REASON_TEXT, CommandAction, NodeState, Reason, Severity
from messages.definitions import (
    Command,
    ControllerOutput,
    Event,
    NumericalOutput,
    RigOutput,
    Status,
    Tick,
)
from messages.keys import LOOP_NODES, SUPERVISOR, Keys
from messages.records import EventRecord, StatusRecord, step_record
from messages.wire import Decoded, Decoder, DecodeStats, Encoder

if TYPE_CHECKING:
    from daemon.config.root import RthsConfig
    from daemon.log.recorder import Recorder

__all__ = ["RunOutcome", "StopFlags", "Supervisor"]

_ABORT_REASONS = (Reason.DEADLINE_CONSECUTIVE, Reason.DEADLINE_RATIO)
_FAULT_SEVERITIES = (Severity.FAULT, Severity.INTERLOCK)


class StopFlags:
    """Set by signal handlers (and nothing else): the loop polls them once a slot."""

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
    steps_on_time: int = 0
    misses: int = 0
    skipped_slots: int = 0
    max_consecutive_misses: int = 0
    late_arrivals: int = 0
    wall_s: float = 0.0
    startup_s: float = 0.0
    rate_hz: float = 0.0
    latency_us: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wake_late_us: np.ndarray = field(default_factory=lambda: np.zeros(0))
    peaks: dict[str, float] = field(default_factory=dict)
    ats: tuple[float, float, float] | None = None
    rt: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    manifests: dict[str, Any] = field(default_factory=dict)
    rejected: dict[str, dict[str, Any]] = field(default_factory=dict)
    node_states: dict[str, str] = field(default_factory=dict)
    safe_stop_s: float | None = None

    @property
    def clean(self) -> bool:
        """The run reached its planned end with no abort and no fault."""
        return self.reason is Reason.COMPLETED and self.exit_code == ExitCode.OK


_PEAK_NAMES = ("u_ss", "a_body", "v_body", "v_bogie", "x_m", "u_c", "f_ss", "current")


class Supervisor:
    """The clock of a run (see the module docstring).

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
        Called about every 100 ms; returns a description of a dead child process, or None.
    """

    def __init__(
        self,
        cfg: RthsConfig,
        run_id: str,
        listen: list[str],
        recorder: Recorder | None = None,
        progress: Callable[[int, int], None] | None = None,
        children_ok: Callable[[], str | None] | None = None,
    ) -> None:
        self.cfg = cfg
        self.run_id = run_id
        self.keys = Keys(run_id)
        self.listen = listen
        self.recorder = recorder
        self.progress = progress
        self.children_ok = children_ok
        self.log = logging.getLogger("rths.supervisor")
        self.encoder = Encoder(run_id)
        self.stats: dict[str, DecodeStats] = {n: DecodeStats() for n in (*LOOP_NODES, "other")}
        self._dec = {
            "numerical": Decoder(run_id, (NumericalOutput,), self.stats["numerical"]),
            "controller": Decoder(run_id, (ControllerOutput,), self.stats["controller"]),
            "rig": Decoder(run_id, (RigOutput,), self.stats["rig"]),
            "event": Decoder(run_id, (Event,), self.stats["other"]),
            "status": Decoder(run_id, (Status,), self.stats["other"]),
        }
        self._store: dict[str, dict[int, Any]] = {"numerical": {}, "controller": {}, "rig": {}}
        self._seen: dict[str, int] = dict.fromkeys(LOOP_NODES, -1)
        """Latest step each node's output arrived for, on time or late."""
        self._lo = 0
        self._hi = -1
        self._late = 0
        self._alive: set[str] = set()
        self._ever_alive: set[str] = set()
        self._states: dict[str, NodeState] = {}
        self._fault: tuple[Reason, str, str] | None = None
        self._lock = threading.Lock()

    # -- callbacks (Zenoh threads: decode, store, flag; no Zenoh calls) -------------------------
    def _output_cb(self, kind: str) -> Callable[[Any], None]:
        dec = self._dec[kind].decode
        store = self._store[kind]
        seen = self._seen
        mono = time.monotonic_ns

        def cb(sample: Any) -> None:
            t = mono()
            res = dec(sample.payload.to_bytes(), None, self._hi)
            if isinstance(res, Decoded):
                k = res.header.step
                if k > seen[kind]:  # the node is alive, late or not (hang detection)
                    seen[kind] = k
                if k < self._lo:
                    self._late += 1
                else:
                    store[k] = (res, t)

        return cb

    def _on_alive(self, sample: Any) -> None:
        import zenoh

        node = self.keys.node_of(str(sample.key_expr))
        if node is None or node == SUPERVISOR:
            return
        if sample.kind == zenoh.SampleKind.PUT:
            self._alive.add(node)
            self._ever_alive.add(node)
            self._note(Severity.INFO, Reason.NONE, node, f"node {node} is up")
        else:
            self._alive.discard(node)
            if node in LOOP_NODES:
                self._set_fault(Reason.NODE_VANISHED, node, f"node {node} vanished")

    def _on_event(self, sample: Any) -> None:
        res = self._dec["event"].decode(sample.payload.to_bytes())
        if not isinstance(res, Decoded):
            return
        ev: Event = res.msg  # type: ignore[assignment]
        node = self.keys.node_of(str(sample.key_expr)) or ev.node.name.lower()
        text = f"{node}: {REASON_TEXT.get(ev.reason, ev.reason.name)}"
        self._note(ev.severity, ev.reason, node, text, res.header.step, ev.value)
        if ev.severity in _FAULT_SEVERITIES:
            self._set_fault(ev.reason, node, text)

    def _on_status(self, sample: Any) -> None:
        res = self._dec["status"].decode(sample.payload.to_bytes())
        if not isinstance(res, Decoded):
            return
        st: Status = res.msg  # type: ignore[assignment]
        node = self.keys.node_of(str(sample.key_expr)) or st.node.name.lower()
        self._states[node] = st.state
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
        log = self.log.warning if severity >= Severity.WARNING else self.log.info
        log("%s", message)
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
        """Wait for the nodes, run the planned steps, stop safely; the outcome."""
        cfg = self.cfg
        set_runtime_env(cfg.zenoh)
        conf = zenoh_config(cfg.zenoh, self.listen, ())
        out = RunOutcome(self.run_id)
        out.rate_hz = 1.0 / cfg.tick_period
        t_start = time.monotonic()
        publish = self.recorder if cfg.record.publish else None
        with open_session(conf) as session, publish_records(publish, session, self.keys):
            keys = self.keys
            live = session.liveliness()
            token = live.declare_token(keys.alive(SUPERVISOR))
            live.declare_subscriber(keys.alive_all, self._on_alive, history=True)
            session.declare_subscriber(keys.events_all, self._on_event)
            session.declare_subscriber(keys.status_all, self._on_status)
            outs = [
                session.declare_subscriber(keys.output(kind), self._output_cb(kind))
                for kind in self._store
            ]
            tick_pub = loop_publisher(session, keys.tick, cfg.zenoh)
            cmd_pub = session.declare_publisher(keys.command)
            try:
                if not self._wait_for_nodes(tick_pub, stop, out):
                    self._note(Severity.FAULT, out.reason, SUPERVISOR, out.message)
                    return out
                out.startup_s = time.monotonic() - t_start
                self._collect_info(session, out)
                out.rt["supervisor"] = [s.as_dict() for s in apply_rt(cfg.rt, SUPERVISOR)]
                out.rt["supervisor"].append(freeze_gc(cfg.rt).as_dict())
                self._record_rt(out)
                t_loop = time.monotonic()
                self._loop(tick_pub, stop, out)
                out.wall_s = time.monotonic() - t_loop
            finally:
                for sub in outs:  # the safe stop's outputs are not steps of the run
                    sub.undeclare()
                thaw_gc()
                self._stop_nodes(cmd_pub, stop, out)
                token.undeclare()
        return out

    def _wait_for_nodes(self, tick_pub: Any, stop: StopFlags, out: RunOutcome) -> bool:
        cfg = self.cfg
        deadline = time.monotonic() + cfg.loop.startup_timeout_s
        next_child = 0.0
        while True:
            up = self._alive >= set(LOOP_NODES)
            if up and tick_pub.matching_status.matching:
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
                    out.reason = Reason.STARTUP_TIMEOUT
                    out.exit_code = ExitCode.STARTUP_FAILURE
                    out.message = f"startup failed: {dead}"
                    return False
            if now > deadline:
                missing = sorted(set(LOOP_NODES) - self._alive)
                out.reason = Reason.STARTUP_TIMEOUT
                out.exit_code = ExitCode.STARTUP_FAILURE
                out.message = (
                    f"not every node came up within {cfg.loop.startup_timeout_s:g} s: "
                    f"missing {', '.join(missing) or 'the tick subscriber'}"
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
        num = out.manifests.get("numerical")
        if num is not None:
            from daemon.log.recorder import Attachment
            from messages.records import ATTACH_MANIFEST

            data = num.get("model_json")
            payload = data.encode() if isinstance(data, str) else json.dumps(num).encode()
            self.recorder.add_attachment(Attachment(ATTACH_MANIFEST, payload))

    def _loop(self, tick_pub: Any, stop: StopFlags, out: RunOutcome) -> None:
        cfg = self.cfg
        dt = cfg.step_dt
        n = max(1, round(cfg.loop.duration_s / dt))
        out.steps_planned = n
        period_ns = round(cfg.tick_period * 1e9)
        deadline_ns = round(cfg.deadline * 1e9)
        window = max(1, round(cfg.loop.ratio_window_s / cfg.tick_period))
        policy = MissPolicy(cfg.loop.abort_consecutive, cfg.loop.abort_ratio, window)
        hold = ForceHold()
        pacer = Pacer(period_ns, round(cfg.loop.spin_us * 1e3))
        lat = np.full(n, np.nan)
        wake = np.full(n, np.nan)
        peaks = dict.fromkeys(_PEAK_NAMES, 0.0)
        tick_ns = np.zeros(n, dtype=np.int64)
        rec = self.recorder
        enc = self.encoder.encode
        put = tick_pub.put
        mono = time.monotonic_ns
        store_n, store_c, store_r = (self._store[k] for k in ("numerical", "controller", "rig"))
        progress = self.progress
        every = max(1, round(0.25 / cfg.tick_period))
        check_children = max(1, round(0.1 / cfg.tick_period))
        last_ats: tuple[float, float, float] | None = None
        reason: Reason | None = None
        hang = cfg.loop.hang_limit
        seen = self._seen

        margin = min(3, hang // 4)

        def hung(j: int) -> Reason | None:
            """A hang: a node with no output for ``hang`` steps; the first of the chain that is
            (nearly: ``margin``) as silent is named, since the nodes after a hung one fall
            silent with it, a step or so later (a message can reach one subscriber and not
            the next when its sender stops)."""
            gaps = [j - seen[name] for name in LOOP_NODES]
            if max(gaps) < hang:
                return None
            i = next(i for i, g in enumerate(gaps) if g >= hang - margin)
            name, gap = LOOP_NODES[i], gaps[i]
            ms = gap * cfg.tick_period * 1e3
            self._set_fault(
                Reason.NODE_HUNG,
                name,
                f"node {name} hung: no output for {gap} steps ({ms:.0f} ms) while its token stayed",
            )
            return Reason.NODE_HUNG

        def close(j: int, wake_us: float) -> Reason | None:
            nonlocal last_ats
            self._lo = j + 1
            rig = store_r.pop(j, None)
            num = store_n.pop(j, None)
            ctl = store_c.pop(j, None)
            on_time = rig is not None and rig[1] <= tick_ns[j] + deadline_ns
            f_used = hold.update(rig[0].msg.f_ss if on_time else None)
            verdict = policy.record(not on_time)
            if on_time:
                out.steps_on_time += 1
            if rig is not None:
                lat[j] = (rig[1] - tick_ns[j]) / 1e3
            if num is not None:
                m = num[0].msg
                for name in ("u_ss", "a_body", "v_body", "v_bogie"):
                    v = abs(getattr(m, name))
                    if v > peaks[name]:
                        peaks[name] = v
            if ctl is not None:
                m = ctl[0].msg
                last_ats = (m.a0, m.a1, m.a2)
                for name in ("x_m", "u_c"):
                    v = abs(getattr(m, name))
                    if v > peaks[name]:
                        peaks[name] = v
            if rig is not None:
                m = rig[0].msg
                for name in ("f_ss", "current"):
                    v = abs(getattr(m, name))
                    if v > peaks[name]:
                        peaks[name] = v
            if rec is not None:
                rec.add_step(
                    step_record(
                        step=j,
                        t=j * dt,
                        tick_ns=int(tick_ns[j]),
                        deadline_miss=not on_time,
                        held=not on_time,
                        consecutive_misses=policy.consecutive,
                        f_ss_applied=f_used,
                        numerical=None if num is None else num[0],
                        controller=None if ctl is None else ctl[0],
                        rig=None if rig is None else rig[0],
                        rig_received_ns=None if rig is None else rig[1],
                        wake_late_us=wake_us,
                        deadline_us=deadline_ns / 1e3,
                    )
                )
            return hung(j) or verdict

        pacer.start()
        k = 0
        pending = -1
        while k < n:
            slot = pacer.wait()
            late_us = slot.late_ns / 1e3
            if slot.skipped:
                out.skipped_slots += slot.skipped
                behind_ms = (slot.late_ns + slot.skipped * period_ns) / 1e6
                self._note(
                    Severity.WARNING,
                    Reason.NONE,
                    SUPERVISOR,
                    f"supervisor woke {behind_ms:.1f} ms late: {slot.skipped} slot(s) skipped",
                    k,
                    float(slot.skipped),
                )
                for _ in range(slot.skipped):
                    v = policy.record(True)
                    reason = reason or v
            if pending >= 0:
                v = close(pending, float(wake[pending]))
                reason = reason or v
                pending = -1
            if reason is None:
                if self._fault is not None:
                    reason = self._fault[0]
                elif stop.should_exit:
                    reason = stop.reason
                elif k % check_children == 0 and self.children_ok is not None:
                    dead = self.children_ok()
                    if dead is not None:
                        self._set_fault(Reason.NODE_VANISHED, "?", dead)
                        reason = Reason.NODE_VANISHED
            if reason is not None:
                break
            self._hi = k
            t_send = mono()
            put(enc(Tick(k * dt, hold.value), k, t_send))
            tick_ns[k] = t_send
            wake[k] = late_us
            pending = k
            k += 1
            out.steps_ticked = k
            if k % every == 0:
                if progress is not None:
                    progress(k, n)
                lo = self._lo
                for store in (store_n, store_c, store_r):  # a message stored just after its
                    for j in list(store):  # step closed: drop it (list(): an atomic copy, as
                        if j < lo:  # the subscriber threads insert meanwhile)
                            store.pop(j, None)
        if pending >= 0:  # the last step: wait out its deadline, then close it
            end = int(tick_ns[pending]) + deadline_ns
            while mono() < end and pending not in store_r:
                time.sleep(50e-6)
            v = close(pending, float(wake[pending]))
            reason = reason or v
        if progress is not None:
            progress(out.steps_ticked, n)
        out.misses = policy.misses
        out.max_consecutive_misses = policy.max_consecutive
        out.late_arrivals = self._late
        out.latency_us = lat[: out.steps_ticked]
        out.wake_late_us = wake[: out.steps_ticked]
        out.peaks = peaks
        out.ats = last_ats
        self._verdict(out, reason, policy)

    def _verdict(self, out: RunOutcome, reason: Reason | None, policy: MissPolicy) -> None:
        cfg = self.cfg
        if reason is None:
            out.reason, out.exit_code = Reason.COMPLETED, ExitCode.OK
            out.message = (
                f"completed {out.steps_ticked} steps; {out.misses} deadline miss(es)"
                f" ({out.skipped_slots} skipped slot(s))"
            )
        elif reason in _ABORT_REASONS:
            out.reason, out.exit_code = reason, ExitCode.ABORTED
            if reason is Reason.DEADLINE_CONSECUTIVE:
                detail = f"{policy.consecutive} in a row (limit {cfg.loop.abort_consecutive})"
            else:
                detail = (
                    f"{policy.window_ratio:.1%} of the last {cfg.loop.ratio_window_s:g} s "
                    f"(limit {cfg.loop.abort_ratio:.1%})"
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
            out.message = f"fault at step {out.steps_ticked}: {text}"
        sev = Severity.INFO if out.exit_code == ExitCode.OK else Severity.FAULT
        self._note(sev, out.reason, SUPERVISOR, out.message, out.steps_ticked)

    def _stop_nodes(self, cmd_pub: Any, stop: StopFlags, out: RunOutcome) -> None:
        """Safe stop, wait for it (bounded), then shut the nodes down."""
        cfg = self.cfg
        reason = out.reason if out.reason is not Reason.NONE else Reason.COMPLETED
        ramp = cfg.loop.safe_stop_ramp_s
        t0 = time.monotonic()
        k = self._hi + 1
        cmd_pub.put(self.encoder.encode(Command(CommandAction.SAFE_STOP, reason, ramp), k))
        hung = self._fault[1] if self._fault and self._fault[0] is Reason.NODE_HUNG else None
        waiting = {n for n in ("controller", "rig") if n in self._alive and n != hung}
        deadline = t0 + ramp + 1.0
        while waiting and time.monotonic() < deadline and not stop.force_exit:
            waiting = {
                n
                for n in waiting
                if n in self._alive
                and self._states.get(n) not in (NodeState.STOPPED, NodeState.FAULT)
            }
            time.sleep(0.005)
        if not waiting:
            out.safe_stop_s = time.monotonic() - t0
            unconfirmed = (
                f" ({hung} hung: not confirmed by it)" if hung in ("controller", "rig") else ""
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
        while self._alive and time.monotonic() < end and not stop.force_exit:
            time.sleep(0.005)
        out.node_states = {n: s.name for n, s in self._states.items()}
        out.rejected = {n: s.as_dict() for n, s in self.stats.items() if s.rejected()}
        if math.isnan(out.wall_s):
            out.wall_s = 0.0
