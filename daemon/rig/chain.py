"""A hybrid loop through any rig backend, in one process: the rig interface's reference user.

Per step k, as the nodes do it with a hardware rig (the controller has no plant model; it adapts
on what the rig measured):

1. numerical: ``y(k)`` from the force held over the step, F_ss(k−1) (or the last good one);
2. controller: ``u_c(k) = ats.command(u_ss, v_body − v_bogie)``;
3. rig: ``backend.write(cmd)``, ``backend.read()`` → x_m(k), v_m(k), F(k);
4. controller: ``ats.observe(x_m(k))`` — NaN (counted, skipped) when no reply came;
5. a step without a reply holds the last good force for step k+1, as the supervisor does.

A trip (DEACTIVATE) ends the test: the numerical substructure stops, the backend ramps the
actuator to neutral over ``loop.safe_stop_ramp_s`` while the chain keeps stepping it, then it is
deactivated. With a :class:`~daemon.log.recorder.Recorder` every step is written as a
:class:`~messages.records.StepRecord` and every rig event as an
:class:`~messages.records.EventRecord` — what the supervisor writes in a run. With ``rate_hz``
the steps are paced on an absolute grid (:class:`~daemon.loop.pacing.Pacer`).

The numerics are those of :func:`daemon.loop.chain.run_chain`: through the ``virtual`` backend
the two give the same histories (a test holds them equal).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from daemon.loop.pacing import Pacer
from daemon.loop.steps import NumericalStep, numerical_backend
from daemon.rig.interface import ReturnType, RigBackend, RigCommand, RigEvent
from daemon.rig.registry import create_backend
from messages.codes import REASON_TEXT, Reason
from messages.keys import RIG
from messages.records import EventRecord, StepRecord
from substructures.controller.ats import Ats

if TYPE_CHECKING:
    from daemon.config.root import RthsConfig
    from daemon.log.recorder import Recorder
    from daemon.loop.steps import LstmBackend, PhysicsBackend

__all__ = ["RigChainResult", "run_rig_chain"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RigChainResult:
    """A loop through a rig backend; arrays over the steps run (SI units).

    Attributes
    ----------
    time
        t_k (s), shape (n,).
    f_applied
        Force handed to numerical step k (N).
    outputs
        y(k) = [u_ss (m), a_body (m/s²), v_body (m/s), v_bogie (m/s)], (n, 4).
    u_c, x_m, v_m, f_ss, current_cmd, current
        Command sent (m), measured displacement (m) and velocity (m/s), measured force (N),
        current sent and in effect (A), (n,).
    fresh
        A reply came for the step (bool, (n,)).
    flags
        RigFlags per step, (n,).
    rtt_ns
        Write-to-reply time per step (ns; 0 without a reply), (n,).
    ats
        [a0 (-), a1 (s), a2 (s²)] after each step, (n, 3).
    events
        Every rig event, in order.
    outcome
        ``"completed"``, ``"tripped"`` (an interlock, the watchdog or a fault ended the test)
        or ``"error"`` (the backend failed; ``error`` says why).
    fault_step
        Step of the first trip or error, None if completed.
    stop_steps
        Steps exchanged during the safe-stop ramp after the fault (-).
    stats
        The backend's counters (:meth:`RigStats.as_dict`).
    """

    time: FloatArray
    f_applied: FloatArray
    outputs: FloatArray
    u_c: FloatArray
    x_m: FloatArray
    v_m: FloatArray
    f_ss: FloatArray
    current_cmd: FloatArray
    current: FloatArray
    fresh: NDArray[np.bool_]
    flags: NDArray[np.int64]
    rtt_ns: NDArray[np.int64]
    ats: FloatArray
    events: list[RigEvent] = field(default_factory=list)
    outcome: str = "completed"
    fault_step: int | None = None
    stop_steps: int = 0
    error: str = ""
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def a_body(self) -> FloatArray:
        """Car-body acceleration (m/s²)."""
        return self.outputs[:, 1]

    @property
    def u_ss(self) -> FloatArray:
        """Target stroke (m)."""
        return self.outputs[:, 0]


def _event_record(ev: RigEvent, mono_ns: int) -> EventRecord:
    return EventRecord(
        mono_ns=mono_ns,
        node=RIG,
        severity=ev.severity.name,
        reason=ev.reason.name,
        code=int(ev.reason),
        message=ev.message,
        step=ev.step,
        value=ev.value if math.isfinite(ev.value) else None,
    )


def run_rig_chain(
    cfg: RthsConfig,
    n_steps: int,
    backend: RigBackend | None = None,
    *,
    numerical: PhysicsBackend | LstmBackend | None = None,
    rate_hz: float | None = None,
    recorder: Recorder | None = None,
    manage_lifecycle: bool = True,
    f_applied: ArrayLike | None = None,
) -> RigChainResult:
    """Run numerical → ATS → rig backend for up to ``n_steps`` steps in this process.

    Parameters
    ----------
    cfg
        The run configuration.
    n_steps
        Steps (-), at most the route's.
    backend
        A rig backend (UNCONFIGURED, or ACTIVE with ``manage_lifecycle=False``); the one
        ``cfg.rig.backend`` names if None.
    numerical
        A numerical backend already built (it is reset); built from ``cfg`` if None.
    rate_hz
        Pace the steps at this rate on an absolute grid; as fast as possible if None.
    recorder
        A started recorder: every step and every rig event is added to it.
    manage_lifecycle
        Configure and activate the backend first, deactivate and clean it up at the end.
    f_applied
        Force to hand numerical step k (N), shape (n_steps,): replays a live run's decisions
        (held forces after misses, from the MCAP's ``f_ss_applied``). None: the chain's own
        F_ss(k−1), held over a step without a reply.

    Raises
    ------
    RuntimeError
        The backend could not be configured or activated (its ``error_message`` says why).
    """
    be = numerical_backend(cfg) if numerical is None else numerical
    num = NumericalStep(be)
    if not 1 <= n_steps <= num.n_steps:
        raise ValueError(f"n_steps must be in 1..{num.n_steps}, got {n_steps}")
    fa = None if f_applied is None else np.asarray(f_applied, dtype=np.float64).ravel()
    if fa is not None and fa.size < n_steps:
        raise ValueError(f"f_applied has {fa.size} values for {n_steps} steps")
    num.reset()
    rig = create_backend(cfg) if backend is None else backend
    if manage_lifecycle:
        for step in (rig.configure, rig.activate):
            if step() is not ReturnType.OK:
                msg = rig.error_message
                rig.shutdown()
                raise RuntimeError(f"rig backend {rig.NAME}: {msg}")
    dt = num.dt
    ats = Ats(cfg.controller.ats, dt)
    cmd = RigCommand()
    st = rig.state
    pacer = None
    if rate_hz is not None:
        pacer = Pacer(round(1e9 / rate_hz), spin_ns=int(cfg.loop.spin_us * 1e3))
        pacer.start()

    n_max = n_steps
    cols = {k: np.zeros(n_max) for k in ("f", "uc", "xm", "vm", "fs", "ic", "i")}
    out_y = np.zeros((n_max, 4))
    out_ats = np.zeros((n_max, 3))
    fresh = np.zeros(n_max, dtype=bool)
    flags = np.zeros(n_max, dtype=np.int64)
    rtt = np.zeros(n_max, dtype=np.int64)
    events: list[RigEvent] = []
    outcome, fault_step, error = "completed", None, ""
    f_hold = 0.0
    consecutive = 0
    n_run = 0

    def flush_events(now_ns: int) -> None:
        for ev in rig.drain_events():
            events.append(ev)
            if recorder is not None:
                recorder.add_event(_event_record(ev, now_ns))

    for k in range(n_steps):
        tick_ns = pacer.wait().planned_ns if pacer is not None else time.monotonic_ns()
        f = f_hold if fa is None else float(fa[k])
        u, a, vb, vg, _r = num.step(k, f)
        u_c = ats.command(u, vb - vg)
        cmd.step = k
        cmd.u_c = u_c
        cmd.x_t = u
        cmd.v_t = vb - vg
        cmd.v_body = vb
        cmd.v_bogie = vg
        rv = rig.exchange(cmd)
        ats.observe(st.x_m if st.fresh else math.nan)
        if st.fresh:
            f_hold = st.force
            consecutive = 0
        else:
            consecutive += 1
        cols["f"][k] = f
        out_y[k] = (u, a, vb, vg)
        cols["uc"][k] = st.u_sent
        cols["xm"][k] = st.x_m
        cols["vm"][k] = st.v_m
        cols["fs"][k] = st.force
        cols["ic"][k] = st.current_cmd
        cols["i"][k] = st.current
        fresh[k] = st.fresh
        flags[k] = st.flags
        rtt[k] = st.rtt_ns
        a0, a1, a2 = ats.coefficients
        out_ats[k] = (a0, a1, a2)
        n_run = k + 1
        now = time.monotonic_ns()
        if recorder is not None:
            recorder.add_step(
                StepRecord(
                    step=k,
                    t=k * dt,
                    tick_ns=tick_ns,
                    deadline_miss=not st.fresh,
                    held=not st.fresh,
                    consecutive_misses=consecutive,
                    f_ss_applied=f_hold,
                    u_ss=u,
                    a_body=a,
                    v_body=vb,
                    v_bogie=vg,
                    r=_r,
                    x_t=u,
                    v_t=vb - vg,
                    u_c=st.u_sent,
                    x_m=st.x_m,
                    v_m=st.v_m,
                    a0=a0,
                    a1=a1,
                    a2=a2,
                    f_ss=st.force,
                    current_cmd=st.current_cmd,
                    current=st.current,
                    stroke_velocity=st.v_m,
                    rig_flags=int(st.flags),
                    lat_rig_us=st.rtt_ns / 1e3 if st.fresh else None,
                )
            )
        flush_events(now)
        if rv is ReturnType.DEACTIVATE:
            outcome, fault_step = "tripped", k
            break
        if rv is ReturnType.ERROR:
            outcome, fault_step, error = "error", k, rig.error_message
            break

    stop_steps = 0
    if outcome == "tripped":
        # the safe stop: keep stepping the rig (ramp to neutral, zero current) until done
        k = n_run
        limit = 10 * max(1, round(rig.ramp_s / dt)) + 10
        while not rig.safe_stop_done and stop_steps < limit:
            if pacer is not None:
                pacer.wait()
            cmd.step = k
            if rig.exchange(cmd) is ReturnType.ERROR:
                error = rig.error_message
                break
            k += 1
            stop_steps += 1
        flush_events(time.monotonic_ns())
    if outcome == "error":
        rig.handle_error()
    elif manage_lifecycle:
        rig.deactivate()
        rig.cleanup()
    stats = rig.stats.as_dict()
    if recorder is not None and outcome != "completed":
        recorder.add_event(
            EventRecord(
                mono_ns=time.monotonic_ns(),
                node=RIG,
                severity="FAULT",
                reason=Reason.NODE_FAULT.name,
                code=int(Reason.NODE_FAULT),
                message=f"{REASON_TEXT[Reason.NODE_FAULT]}: rig {outcome} at step {fault_step}",
                step=fault_step,
            )
        )
    n = n_run
    return RigChainResult(
        time=np.arange(n) * dt,
        f_applied=cols["f"][:n],
        outputs=out_y[:n],
        u_c=cols["uc"][:n],
        x_m=cols["xm"][:n],
        v_m=cols["vm"][:n],
        f_ss=cols["fs"][:n],
        current_cmd=cols["ic"][:n],
        current=cols["i"][:n],
        fresh=fresh[:n],
        flags=flags[:n],
        rtt_ns=rtt[:n],
        ats=out_ats[:n],
        events=events,
        outcome=outcome,
        fault_step=fault_step,
        stop_steps=stop_steps,
        error=error,
        stats=stats,
    )
