"""The loop in one process: a run's offline twin, its monolithic reference, a rig's test driver.

:func:`run_chain` executes the per-step numerics of the node processes in their order, through
any rig backend, without transport or (unless asked) clock. Per step k:

1. numerical: ``y(k)`` with the force held over the step, F_ss(k−1) (or the last good one);
2. controller: the ATS adapts on the rig's x_m(k−1), then commands
   ``u_c(k) = ats.command(u_ss, v_body − v_bogie)``;
3. rig: ``backend.write(cmd)``, ``backend.read()`` → x_m(k), v_m(k), F(k);
4. a step without a reply holds the last good force for step k+1, as a live run does.

Given the forces a live run handed its numerical steps (``f_applied``, the MCAP's
``f_ss_applied``) and whether its controller adapted on each measurement (``observed``, the
MCAP's ``ats_observed``), it reproduces that run bit for bit, misses and holds included. With
``reference=True`` it is the monolithic simulation of the same condition: the physics with the
Dahl damper inside, no actuator, no delay, no load-cell noise (the ``virtual`` backend's perfect
rig: x_m = u_ss, v_m = v_body − v_bogie).

A trip (DEACTIVATE) ends the test: the numerical substructure stops, the backend ramps the
actuator to neutral over ``loop.safe_stop_ramp_s`` while the chain keeps stepping it. With a
:class:`~daemon.log.recorder.Recorder` every step is written as a
:class:`~messages.records.StepRecord` and every rig event as an
:class:`~messages.records.EventRecord`, as the supervisor writes them; with ``rate_hz`` the
steps are paced on an absolute grid (:class:`~daemon.loop.pacing.Pacer`).

:func:`accuracy` compares a hybrid result with its reference.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from daemon.lifecycle import ReturnType
from daemon.loop.pacing import Pacer
from daemon.loop.steps import ControllerStep, NumericalStep, numerical_backend
from daemon.rig.interface import RigCommand
from daemon.rig.registry import create_backend
from daemon.rig.virtual import VirtualRig
from messages.codes import REASON_TEXT, Reason, Severity
from messages.definitions import ControllerOutput, NumericalOutput, RigOutput
from messages.keys import RIG
from messages.records import EventRecord, StepRecord, step_record
from substructures.controller.metrics import (
    benchmark_criteria,
    cross_correlation_delay,
    nrmse,
    peak_error,
    peak_value_error,
    rms_value_error,
    switching_timing,
)

if TYPE_CHECKING:
    from daemon.config.root import RthsConfig
    from daemon.log.recorder import Recorder
    from daemon.loop.steps import NumericalBackend
    from daemon.rig.interface import RigBackend, RigEvent

__all__ = ["ChainResult", "accuracy", "recorded_decisions", "run_chain"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ChainResult:
    """One run of the chain: every signal over the steps k = 0 … n−1, in SI units.

    One result type for every use (a run's twin, the reference, a hardware rig's test), after
    python-control's ``TimeResponseData``: the signals are named attributes.

    Attributes
    ----------
    time
        t_k = k·dt (s).
    f_applied
        Force handed to numerical step k, F_ss(k−1) or the one held (N).
    u_ss, a_body, v_body, v_bogie, r
        The numerical substructure's y(k) (m, m/s², m/s, m/s) and the irregularity under the
        front wheelset (m).
    x_t, v_t, u_c
        Target displacement (m) and velocity (m/s); actuator command sent (m): the ATS's u_c,
        or the safe-stop ramp's value.
    a0, a1, a2
        ATS coefficients that gave u_c(k) (-, s, s²).
    observed
        The ATS adapted on x_m(k−1) before commanding u_c(k) (bool).
    x_m, v_m, f_ss
        Measured displacement (m), velocity (m/s) and damper force (N).
    current_cmd, current
        Coil current sent and in effect (A).
    fresh
        A reply came for the step (bool).
    flags
        :class:`~messages.codes.RigFlags` per step.
    rtt_ns
        Write-to-reply time per step (ns; 0 without a reply).
    ats_final
        The compensator's gains on x_t, ẋ_t, ẍ_t after the last measurement (-, s, s²): the
        ATS's (a0, a1, a2), the AMB's (θ0, θ1, θ2).
    compensator
        Which compensator ran (``controller.compensator``: ``"ats"`` or ``"amb"``).
    compensator_final
        All of the compensator's coefficients then: the ATS's three, the AMB's θ0 … θ3
        (-, s, s², s³).
    events
        Every rig event, in order.
    outcome
        ``"completed"``, ``"tripped"`` (an interlock, the watchdog or a fault ended the test)
        or ``"error"`` (the backend failed; ``error`` says why).
    fault_step
        Step of the first trip or error, None if completed.
    stop_steps
        Steps exchanged during the safe-stop ramp after a trip (-).
    stats
        The backend's counters (:meth:`~daemon.rig.interface.RigStats.as_dict`).
    """

    time: FloatArray
    f_applied: FloatArray
    u_ss: FloatArray
    a_body: FloatArray
    v_body: FloatArray
    v_bogie: FloatArray
    r: FloatArray
    x_t: FloatArray
    v_t: FloatArray
    u_c: FloatArray
    a0: FloatArray
    a1: FloatArray
    a2: FloatArray
    observed: NDArray[np.bool_]
    x_m: FloatArray
    v_m: FloatArray
    f_ss: FloatArray
    current_cmd: FloatArray
    current: FloatArray
    fresh: NDArray[np.bool_]
    flags: NDArray[np.int64]
    rtt_ns: NDArray[np.int64]
    ats_final: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    compensator_final: tuple[float, ...] = ()
    compensator: str = "ats"
    events: list[RigEvent] = field(default_factory=list)
    outcome: str = "completed"
    fault_step: int | None = None
    stop_steps: int = 0
    error: str = ""
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def outputs(self) -> FloatArray:
        """y(k) = [u_ss (m), a_body (m/s²), v_body (m/s), v_bogie (m/s)], shape (n, 4)."""
        return np.column_stack((self.u_ss, self.a_body, self.v_body, self.v_bogie))

    @property
    def ats(self) -> FloatArray:
        """[a0 (-), a1 (s), a2 (s²)] that gave each u_c(k), shape (n, 3)."""
        return np.column_stack((self.a0, self.a1, self.a2))


_FLOATS = (
    "f_applied", "u_ss", "a_body", "v_body", "v_bogie", "r", "x_t", "v_t", "u_c", "a0", "a1",
    "a2", "x_m", "v_m", "f_ss", "current_cmd", "current",
)  # fmt: skip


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


def _replayed(values: ArrayLike | None, n: int, what: str, dtype: type) -> NDArray[Any] | None:
    if values is None:
        return None
    a = np.asarray(values, dtype=dtype).ravel()
    if a.size < n:
        raise ValueError(f"{what} has {a.size} values for {n} steps")
    return a


def run_chain(
    cfg: RthsConfig,
    n_steps: int,
    *,
    rig: RigBackend | None = None,
    reference: bool = False,
    numerical: NumericalBackend | None = None,
    f_applied: ArrayLike | None = None,
    observed: ArrayLike | None = None,
    rate_hz: float | None = None,
    recorder: Recorder | None = None,
    manage_lifecycle: bool = True,
) -> ChainResult:
    """Run numerical → controller → rig for up to ``n_steps`` steps in this process.

    Parameters
    ----------
    cfg
        The configuration the nodes would run.
    n_steps
        Steps (-), at most the route's.
    rig
        A rig backend (UNCONFIGURED, or ACTIVE with ``manage_lifecycle=False``); the one
        ``cfg.rig.backend`` names if None.
    reference
        The monolithic reference: no compensation, the ``virtual`` backend's perfect rig.
    numerical
        A numerical backend already built (it is reset here); built from ``cfg`` if None.
    f_applied
        Force to hand numerical step k (N), shape (n_steps,): replays a live run's decisions.
        None: F_ss(k−1) of the chain itself, the last good one held over a step with no reply.
    observed
        Whether the controller adapted on x_m(k−1) before commanding step k, shape (n_steps,):
        replays a live run's. None: whenever the rig replied.
    rate_hz
        Pace the steps at this rate on an absolute grid; as fast as possible if None.
    recorder
        A started recorder: every step and every rig event is added to it.
    manage_lifecycle
        Configure and activate the backend first, deactivate and clean it up at the end.

    Raises
    ------
    ValueError
        ``n_steps`` outside the route, too few replayed values, a rig given with
        ``reference``.
    RuntimeError
        The backend could not be configured or activated (its ``error_message`` says why).
    """
    own = numerical_backend(cfg) if numerical is None else None
    try:
        num = NumericalStep(numerical if own is None else own)
        return _run_chain(
            cfg, n_steps, num, rig, reference, f_applied, observed, rate_hz, recorder,
            manage_lifecycle,
        )  # fmt: skip
    finally:
        close = getattr(own, "close", None)  # an OpenSees model: its domain is wiped
        if close is not None:
            close()


def _run_chain(
    cfg: RthsConfig,
    n_steps: int,
    num: NumericalStep,
    rig: RigBackend | None,
    reference: bool,
    f_applied: ArrayLike | None,
    observed: ArrayLike | None,
    rate_hz: float | None,
    recorder: Recorder | None,
    manage_lifecycle: bool,
) -> ChainResult:
    if not 1 <= n_steps <= num.n_steps:
        raise ValueError(f"n_steps must be in 1..{num.n_steps}, got {n_steps}")
    fa = _replayed(f_applied, n_steps, "f_applied", np.float64)
    obs = _replayed(observed, n_steps, "observed", np.bool_)
    if reference and rig is not None:
        raise ValueError("the reference runs its own perfect rig; give no rig")
    num.reset()
    backend = VirtualRig(cfg, reference=True) if reference else create_backend(cfg)
    backend = backend if rig is None else rig
    if manage_lifecycle:
        _bring_up(backend)
    ctl = ControllerStep(cfg, reference=reference)
    out = _Columns(n_steps)
    loop = _ChainLoop(cfg, num, ctl, backend, out, recorder, rate_hz)
    n_run = loop.run(n_steps, fa, obs)
    if loop.outcome == "tripped":
        loop.safe_stop(n_run)
    if loop.outcome == "error":
        backend.handle_error()
    elif manage_lifecycle:
        backend.deactivate()
        backend.cleanup()
    loop.record_end()
    coef = ctl.coefficients
    return out.result(
        n_run,
        num.dt,
        ats_final=(coef[0], coef[1], coef[2]),
        compensator_final=coef,
        compensator=cfg.controller.compensator,
        events=loop.events,
        outcome=loop.outcome,
        fault_step=loop.fault_step,
        stop_steps=loop.stop_steps,
        error=loop.error,
        stats=backend.stats.as_dict(),
    )


def _bring_up(backend: RigBackend) -> None:
    for step in (backend.configure, backend.activate):
        if step() is not ReturnType.OK:
            msg = backend.error_message
            backend.shutdown()
            raise RuntimeError(f"rig backend {backend.NAME}: {msg}")


class _Columns:
    """The signals of a chain run, filled step by step."""

    def __init__(self, n: int) -> None:
        self.f = {name: np.zeros(n) for name in _FLOATS}
        self.observed = np.zeros(n, dtype=bool)
        self.fresh = np.zeros(n, dtype=bool)
        self.flags = np.zeros(n, dtype=np.int64)
        self.rtt_ns = np.zeros(n, dtype=np.int64)

    def result(self, n: int, dt: float, **rest: Any) -> ChainResult:
        return ChainResult(
            time=np.arange(n) * dt,
            observed=self.observed[:n],
            fresh=self.fresh[:n],
            flags=self.flags[:n],
            rtt_ns=self.rtt_ns[:n],
            **{name: a[:n] for name, a in self.f.items()},
            **rest,
        )


class _ChainLoop:
    """The steps of :func:`run_chain`: numerical, controller and rig in turn, then a safe stop."""

    def __init__(
        self,
        cfg: RthsConfig,
        num: NumericalStep,
        ctl: ControllerStep,
        backend: RigBackend,
        out: _Columns,
        recorder: Recorder | None,
        rate_hz: float | None,
    ) -> None:
        self.num, self.ctl, self.backend, self.out, self.recorder = num, ctl, backend, out, recorder
        self.dt = num.dt
        self.cmd = RigCommand()
        self.pacer = None
        if rate_hz is not None:
            self.pacer = Pacer(round(1e9 / rate_hz), spin_ns=int(cfg.loop.spin_us * 1e3))
            self.pacer.start()
        self.events: list[RigEvent] = []
        self.outcome, self.fault_step, self.error, self.stop_steps = "completed", None, "", 0

    def _tick(self) -> tuple[int, float | None]:
        """(planned tick time (ns), wake-up lateness (µs) or None when not paced)."""
        if self.pacer is None:
            return time.monotonic_ns(), None
        slot = self.pacer.wait()
        return slot.planned_ns, slot.late_ns / 1e3

    def run(self, n: int, fa: NDArray[Any] | None, obs: NDArray[Any] | None) -> int:
        """Steps 0 … n−1, or until a trip or an error; the number of steps run."""
        num, ctl, backend, cmd, c = self.num, self.ctl, self.backend, self.cmd, self.out.f
        st = backend.state
        f_hold = 0.0
        consecutive = 0
        for k in range(n):
            tick_ns, wake_us = self._tick()
            f = f_hold if fa is None else float(fa[k])
            u, a, vb, vg, r = num.step(k, f)
            n_ns = time.monotonic_ns()
            if k > 0 and (st.fresh if obs is None else obs[k]):
                ctl.observe(st.x_m)
            x_t, v_t, u_c, a0, a1, a2, seen = ctl.step(u, vb, vg)
            cmd.step, cmd.u_c, cmd.x_t, cmd.v_t, cmd.v_body, cmd.v_bogie = k, u_c, x_t, v_t, vb, vg
            c_ns = time.monotonic_ns()
            rv = backend.exchange(cmd)
            r_ns = time.monotonic_ns()
            if st.fresh:
                f_hold = st.force
                consecutive = 0
            else:
                consecutive += 1
            row = (
                f, u, a, vb, vg, r, x_t, v_t, st.u_sent, a0, a1, a2, st.x_m, st.v_m, st.force,
                st.current_cmd, st.current,
            )  # fmt: skip
            for name, v in zip(_FLOATS, row, strict=True):
                c[name][k] = v
            self.out.observed[k] = seen
            self.out.fresh[k] = st.fresh
            self.out.flags[k] = st.flags
            self.out.rtt_ns[k] = st.rtt_ns
            if self.recorder is not None:
                self._record(k, tick_ns, wake_us, consecutive, f_hold, row, seen, n_ns, c_ns, r_ns)
            self._flush_events()
            if rv is ReturnType.DEACTIVATE:
                self.outcome, self.fault_step = "tripped", k
                return k + 1
            if rv is ReturnType.ERROR:
                self.outcome, self.fault_step, self.error = "error", k, backend.error_message
                return k + 1
        if st.fresh and obs is None:  # the last measurement, for ats_final
            ctl.observe(st.x_m)
        return n

    def _record(
        self,
        k: int,
        tick_ns: int,
        wake_us: float | None,
        consecutive: int,
        f_hold: float,
        row: tuple[float, ...],
        seen: bool,
        n_ns: int,
        c_ns: int,
        r_ns: int,
    ) -> None:
        assert self.recorder is not None
        st = self.backend.state
        f, u, a, vb, vg, r, x_t, v_t, u_c, a0, a1, a2 = row[:12]
        late = 0.0 if wake_us is None else wake_us
        numerical = NumericalOutput(
            u, a, vb, vg, r, f, (n_ns - tick_ns) / 1e3, late, 0.0, tick_ns, 0, 0
        )
        controller = ControllerOutput(x_t, v_t, u_c, a0, a1, a2, vb, vg, 0.0, int(seen))
        rig = None
        if st.fresh:
            rig = RigOutput(st.force, st.current_cmd, st.current, st.x_m, st.v_m, 0.0, st.flags)
        self.recorder.add_step(
            step_record(
                step=k,
                t=k * self.dt,
                tick_ns=tick_ns,
                deadline_miss=not st.fresh,
                consecutive_misses=consecutive,
                f_ss_applied=f_hold,
                numerical=(n_ns, numerical),
                controller=(c_ns, controller),
                rig=None if rig is None else (r_ns, rig),
                rig_received_ns=None if rig is None else r_ns,
                force_latency_us=None if rig is None else (r_ns - tick_ns) / 1e3,
                missing=() if rig is not None else (RIG,),
            )
        )

    def _flush_events(self) -> None:
        evs = self.backend.drain_events()
        if not evs:
            return
        self.events.extend(evs)
        if self.recorder is not None:
            now = time.monotonic_ns()
            for ev in evs:
                self.recorder.add_event(_event_record(ev, now))

    def safe_stop(self, k: int) -> None:
        """Keep stepping the tripped backend (ramp to neutral, zero current) until it is done."""
        backend, cmd = self.backend, self.cmd
        limit = 10 * max(1, round(backend.ramp_s / self.dt)) + backend.confirm_steps + 10
        while not backend.safe_stop_done and self.stop_steps < limit:
            if self.pacer is not None:
                self.pacer.wait()
            cmd.step = k
            if backend.exchange(cmd) is ReturnType.ERROR:
                self.error = backend.error_message
                break
            k += 1
            self.stop_steps += 1
        self._flush_events()

    def record_end(self) -> None:
        """A trip or an error is a fault event of the rig."""
        if self.recorder is None or self.outcome == "completed":
            return
        text = f"{REASON_TEXT[Reason.NODE_FAULT]}: rig {self.outcome} at step {self.fault_step}"
        self.recorder.add_event(
            EventRecord(
                mono_ns=time.monotonic_ns(),
                node=RIG,
                severity="FAULT",
                reason=Reason.NODE_FAULT.name,
                code=int(Reason.NODE_FAULT),
                message=text,
                step=self.fault_step,
            )
        )


def recorded_decisions(steps: Sequence[StepRecord]) -> tuple[FloatArray, NDArray[np.bool_]]:
    """What a recorded run decided, for :func:`run_chain` to replay it: ``(f_applied, observed)``.

    ``f_applied[k]`` is the force the supervisor passed on when it closed step k−1
    (``f_ss_applied``; F(−1) = 0); ``observed[k]`` whether the controller adapted on x_m(k−1)
    before commanding step k (``ats_observed``; taken as True where the controller's output was
    not recorded). ``steps`` are the run's step records in order from step 0.
    """
    n = len(steps)
    f_applied = np.zeros(n)
    if n > 1:
        f_applied[1:] = [s.f_ss_applied for s in steps[:-1]]
    observed = np.array([s.ats_observed is not False for s in steps], dtype=bool)
    return f_applied, observed


def _stop_cause(res: ChainResult) -> str | None:
    """Why a run stopped early: its first interlock or fault (reason and message), else its
    error; None when it completed."""
    if res.outcome == "completed":
        return None
    for e in res.events:
        if e.severity >= Severity.FAULT:
            return f"{e.reason.name}: {e.message}"
    return res.error or None


def accuracy(
    hybrid: ChainResult, ref: ChainResult, dt: float, *, switching: bool = False
) -> dict[str, Any]:
    """Accuracy of a hybrid run against its monolithic reference, and the actuator tracking.

    Returns fractions (not %):

    - ``peak_value_error``: ``(max|ŷ| − max|y|)/max|y|`` per output (the seed's "peak
      acceleration error"), for ``a_body``, ``u_ss`` and ``v_body``;
    - ``peak_error``: ``max|ŷ − y| / max|y|`` per output (the project's J3 of a response,
      the benchmark's J5/J8/J9 form), for the same outputs;
    - ``rms_value_error``: ``RMS(ŷ)/RMS(y) − 1`` of the outputs, the damper force ``f_ss``
      and the coil current ``current``;
    - ``benchmark``: the vRTHS benchmark's J1–J9
      (:data:`~substructures.controller.metrics.BENCHMARK_CRITERIA`; J1 in s);
    - ``tracking``: x_m against u_ss of the same run: cross-correlation delay (s), NRMSE over
      the range of u_ss;
    - ``switching`` (with ``switching``, for an on-off law): the timing of the commanded
      current's switches against the reference's
      (:class:`~substructures.controller.metrics.SwitchTiming`, times in s);
    - ``ats``: the gains on x_t, ẋ_t, ẍ_t at the end of the hybrid run;
    - ``compensator``: which compensator ran and all its coefficients at the end;
    - ``outcome`` (``completed``, ``tripped``, ``error``), ``stopped_at_step`` (None when it
      completed) and ``stop`` (the first interlock or fault: its reason and message): a run
      that stopped early is judged over the steps it ran, ``steps``, and says so.
    """
    n = min(hybrid.u_ss.size, ref.u_ss.size)
    names = ("u_ss", "a_body", "v_body")
    pair = {k: (getattr(ref, k)[:n], getattr(hybrid, k)[:n]) for k in names}
    levels = {k: (getattr(ref, k)[:n], getattr(hybrid, k)[:n]) for k in (*names, "f_ss", "current")}
    a0, a1, a2 = hybrid.ats_final
    out: dict[str, Any] = {
        "steps": n,
        "peak_value_error": {k: peak_value_error(y, yh) for k, (y, yh) in pair.items()},
        "peak_error": {k: peak_error(y, yh) for k, (y, yh) in pair.items()},
        "rms_value_error": {k: rms_value_error(y, yh) for k, (y, yh) in levels.items()},
        "benchmark": benchmark_criteria(
            hybrid.x_t[:n],
            hybrid.x_m[:n],
            ref.u_ss[:n],
            hybrid.a_body[:n],
            ref.a_body[:n],
            hybrid.v_body[:n],
            ref.v_body[:n],
            dt,
        ),
        "tracking": {
            "delay_s": cross_correlation_delay(hybrid.u_ss[:n], hybrid.x_m[:n], dt),
            "nrmse": nrmse(hybrid.u_ss[:n], hybrid.x_m[:n]),
        },
        "ats": {"a0": float(a0), "a1": float(a1), "a2": float(a2)},
        "compensator": {
            "name": hybrid.compensator,
            "coefficients": [float(c) for c in hybrid.compensator_final],
        },
        "outcome": hybrid.outcome,
        "stopped_at_step": hybrid.fault_step,
        "stop": _stop_cause(hybrid),
    }
    if switching:
        out["switching"] = switching_timing(
            ref.current_cmd[:n], hybrid.current_cmd[:n], dt
        )._asdict()
    return out
