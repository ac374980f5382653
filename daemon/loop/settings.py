"""Configuration sections of the real-time loop: ``[loop]``, ``[zenoh]``, ``[numerical]``,
``[controller]``, ``[rig]``, ``[rt]`` and ``[record]``.

Each is a frozen pydantic model composed into :class:`~daemon.config.root.RthsConfig`; physics
parameters stay in :mod:`substructures.params` (the plant and the ATS compensator are
:class:`~substructures.params.ActuatorParams` and :class:`~substructures.params.AtsParams`; the
MR damper is the top-level ``[damper]`` section, the front damper's law ``rig.law``).
Checks that need two sections (a deadline against the step rate) are in
:func:`daemon.config.root.check_cross_fields`; checks that need the machine (a port in use, a model
folder) in :func:`daemon.loop.preflight.preflight`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator
from pydantic_core import PydanticCustomError

from daemon.rig.settings import InterlockLimits, OpenFrescoSettings, UdpSettings
from daemon.transport.settings import AccessControlConfig, TlsConfig
from substructures.params import ActuatorParams, AtsParams, DamperLaw, SkyhookParams

__all__ = [
    "ControllerConfig",
    "LoadCellParams",
    "LoopConfig",
    "NumericalConfig",
    "RecordConfig",
    "RigConfig",
    "RtConfig",
    "ZenohConfig",
]

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
NodeName = Literal["supervisor", "numerical", "controller", "rig"]
LOOP_NODE_NAMES: tuple[str, ...] = ("numerical", "controller", "rig")


class _Section(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class LoopConfig(_Section):
    """The supervisor's clock and deadline policy (DESIGN.md, "Real-time loop").

    A step k is *missed* when the rig's force F_ss(k) has not reached the supervisor within
    ``deadline_s`` of Tick(k); the supervisor then holds the last good force for step k+1. A
    tick slot the supervisor itself could not serve in time (it woke more than a period late)
    is skipped and counted as a miss as well. The run is aborted, with a safe stop, after
    ``abort_consecutive`` misses in a row or when more than ``abort_ratio`` of the steps of
    the last ``ratio_window_s`` missed. A process that goes silent for ``hang_steps`` steps
    (a hang: its liveliness token stays) is a fault, named, with a safe stop
    (:attr:`hang_limit`).
    """

    rate_hz: Positive | None = Field(
        None,
        le=10_000.0,
        description=(
            "pacing rate of the steps (Hz); None: real time, 1/dt of the numerical substructure "
            "(simulation.output_rate_hz). Another value runs the virtual test time-scaled"
        ),
    )
    deadline_s: Positive | None = Field(
        None, description="time from Tick(k) by which F_ss(k) must arrive (s); None: one period"
    )
    duration_s: Positive = Field(10.0, description="length of a run (s of simulated time)")
    spin_us: NonNegative = Field(
        300.0,
        le=5_000.0,
        description="sleep until this long before a tick, then spin on the clock (µs)",
    )
    abort_consecutive: Annotated[int, Field(ge=1)] = Field(
        250,
        description=(
            "abort after this many deadline misses in a row (-); the default suits a virtual "
            "test on a shared machine, a real rig wants far fewer (deploy/bench.toml: 25)"
        ),
    )
    abort_ratio: Annotated[float, Field(gt=0, le=1)] = Field(
        0.5, description="abort when the miss ratio over the window exceeds this (-)"
    )
    hang_steps: Annotated[int, Field(ge=2)] | None = Field(
        None,
        description=(
            "a process silent this many steps while its token stays (a hang) is a fault, "
            "NODE_HUNG: the supervisor names the first node of the chain whose output stopped, "
            "a node stops the rig when its input stops (-); None: abort_consecutive"
        ),
    )
    ratio_window_s: Positive = Field(
        5.0, description="window of the miss ratio (s of steps); checked once the window is full"
    )
    safe_stop_ramp_s: Positive = Field(
        0.5, le=60.0, description="safe stop: actuator ramp to neutral, current to zero (s)"
    )
    startup_timeout_s: Positive = Field(
        60.0, description="how long the supervisor waits for every node to come up (s)"
    )
    shutdown_timeout_s: Positive = Field(
        5.0, description="graceful shutdown: how long children get to exit before a kill (s)"
    )
    spawn: list[Literal["numerical", "controller", "rig"]] = Field(
        default_factory=lambda: list(LOOP_NODE_NAMES),
        description=(
            "nodes `rths run` starts as local child processes; the others must be started with "
            "`rths node NAME` (on other machines) and are waited for"
        ),
    )
    status_interval_s: Positive = Field(
        0.25, description="period of each node's status message (s)"
    )

    @field_validator("spawn")
    @classmethod
    def _unique(cls, v: list[str]) -> list[str]:
        if len(set(v)) != len(v):
            raise ValueError("each node at most once")
        return v

    @property
    def hang_limit(self) -> int:
        """Steps of silence that make a process hung: ``hang_steps``, else ``abort_consecutive``."""
        return self.hang_steps if self.hang_steps is not None else self.abort_consecutive


class ZenohConfig(_Section):
    """Zenoh transport: peer mode, loopback only and no multicast scouting by default.

    The supervisor listens on ``listen``; every node listens on ``node_listen`` and connects
    to ``connect`` (default: the supervisor's endpoints), and the peers find each other by
    gossip over those sessions. A port of 0 in the supervisor's endpoint means a free port
    chosen at start (passed to the nodes it spawns); nodes on other machines need a fixed one.

    Multi-host (deploy/README.md): ``routers`` names Zenoh routers (``rths router``) that every
    process connects to, and refuses to start without (after ``connect_timeout_s``); in
    ``client`` mode nothing of rths listens and all traffic goes through the routers.
    ``[zenoh.tls]`` puts every link under mutual TLS and ``[zenoh.access_control]`` admits only
    the listed certificate names (:mod:`daemon.security`).
    """

    mode: Literal["peer", "client"] = Field(
        "peer",
        description="Zenoh session mode of every rths process: 'peer' (direct links) or "
        "'client' (through zenoh.routers only; nothing of rths listens)",
    )
    listen: list[str] = Field(
        default_factory=lambda: ["tcp/127.0.0.1:0"],
        min_length=1,
        description="supervisor's listen endpoints; port 0: a free port chosen at start",
    )
    node_listen: list[str] = Field(
        default_factory=lambda: ["tcp/127.0.0.1:0"],
        description="listen endpoints of each node (port 0: any free port)",
    )
    connect: list[str] | None = Field(
        None, description="endpoints a node connects to; None: the supervisor's `listen`"
    )
    multicast_scouting: bool = Field(False, description="scout for peers by UDP multicast")
    express: bool = Field(True, description="publish loop messages without batching")
    priority: Literal["real_time", "interactive_high", "interactive_low", "data_high", "data"] = (
        Field("real_time", description="Zenoh priority of the loop messages")
    )
    congestion_control: Literal["block", "drop"] = Field(
        "block", description="when a link is congested: block the publisher or drop the sample"
    )
    lowlatency: bool = Field(
        False,
        description=(
            "Zenoh's low-latency unicast transport (disables QoS, so priorities are ignored); "
            "refused in peer mode, where it breaks the mesh"
        ),
    )
    runtime_threads: Annotated[int, Field(ge=1, le=16)] | None = Field(
        1,
        description="worker threads of each Zenoh rx/tx runtime per process (ZENOH_RUNTIME)",
    )
    routers: list[str] = Field(
        default_factory=list,
        description="Zenoh routers (rths router) every process connects to; empty: none",
    )
    connect_timeout_s: Positive = Field(
        10.0, le=600.0, description="how long a process tries to reach the routers at start (s)"
    )
    tls: TlsConfig = TlsConfig()
    access_control: AccessControlConfig = AccessControlConfig()

    @field_validator("listen", "node_listen", "connect", "routers")
    @classmethod
    def _endpoints(cls, v: list[str] | None) -> list[str] | None:
        for ep in v or ():
            proto, sep, addr = ep.partition("/")
            if not sep or not proto or not addr:
                raise ValueError(f"endpoint {ep!r} is not PROTOCOL/ADDRESS (tcp/127.0.0.1:7447)")
        return v

    @model_validator(mode="after")
    def _security(self) -> ZenohConfig:
        from daemon.transport.security import endpoint_errors

        problems = endpoint_errors(self)
        if self.mode == "client" and not self.routers:
            problems.insert(0, ("zenoh.routers", [], "client mode needs at least one router"))
        if self.lowlatency and self.mode == "peer":
            problems.insert(
                0,
                (
                    "zenoh.lowlatency",
                    True,
                    "Zenoh's low-latency transport does not hold the loop's peer mesh together "
                    "(the nodes' liveliness tokens vanish as they come up: every run faulted at "
                    "step 0 when tried); leave it off in peer mode",
                ),
            )
        if problems:  # reported at their own location by daemon.config.root.field_errors
            location, value, reason = problems[0]
            raise PydanticCustomError(
                "cross_field", "{reason}", {"location": location, "value": value, "reason": reason}
            )
        return self


class NumericalConfig(_Section):
    """The numerical substructure: the LSTM or the physics reference model."""

    backend: Literal["physics", "lstm"] = Field(
        "lstm",
        description=(
            "'lstm': the trained model (numerical.model, or the bundled one); 'physics': the "
            "train-bridge reference model stepped in the loop"
        ),
    )
    model: Path | None = Field(
        None,
        description=(
            "LSTM model folder, or 'bundled:500hz' / 'bundled:1khz' for a bundled model "
            "(daemon/data/model, daemon/data/model-1khz); None: the bundled model trained at "
            "the simulation's dt"
        ),
    )
    outside_training: bool = Field(
        False,
        description=(
            "let the LSTM run a vehicle, bridge, contact or speed other than its training "
            "dataset's (refused otherwise): its outputs are then not the physics; for timing "
            "runs only, e.g. bench/loop.py's lengthened route"
        ),
    )

    @field_validator("model")
    @classmethod
    def _bundled_name(cls, v: Path | None) -> Path | None:
        from daemon.errors import InputError
        from daemon.store.model import BUNDLED_PREFIX, bundled_model_path

        if v is not None and str(v).startswith(BUNDLED_PREFIX):
            try:
                bundled_model_path(str(v)[len(BUNDLED_PREFIX) :])
            except InputError as exc:
                raise ValueError(str(exc)) from None
        return v


class ControllerConfig(_Section):
    """The controller node: ATS compensation and the actuator (virtual plant model)."""

    ats: AtsParams = AtsParams()
    actuator: ActuatorParams = ActuatorParams()


class LoadCellParams(_Section):
    """The virtual load cell between the damper and the loop: noise and quantisation.

    Noise is white and Gaussian, given either as an rms force or as a signal-to-noise ratio
    against the full scale: ``noise_rms = full_scale_n / 10^(snr_db / 20)``. Quantisation
    rounds to steps of ``2·full_scale_n / 2^adc_bits`` and clips to ±full scale.
    """

    noise_rms_n: NonNegative | None = Field(None, description="load-cell noise (N rms)")
    snr_db: float | None = Field(
        None, ge=0, le=200, description="load-cell SNR against full scale (dB); or noise_rms_n"
    )
    full_scale_n: Positive = Field(20e3, description="load-cell range ±full scale (N)")
    adc_bits: Annotated[int, Field(ge=2, le=32)] | None = Field(
        None, description="ADC resolution over ±full scale (bits); None: no quantisation"
    )
    seed: int = Field(0, description="seed of the noise sequence (-)")

    @model_validator(mode="after")
    def _one_noise(self) -> LoadCellParams:
        if self.noise_rms_n is not None and self.snr_db is not None:
            raise ValueError("give the load-cell noise as noise_rms_n or as snr_db, not both")
        return self

    @property
    def noise_rms(self) -> float:
        """Noise (N rms): from ``noise_rms_n`` or ``snr_db``; 0 when neither is set."""
        if self.noise_rms_n is not None:
            return float(self.noise_rms_n)
        if self.snr_db is not None:
            return float(self.full_scale_n / 10.0 ** (self.snr_db / 20.0))
        return 0.0


def _default_law() -> DamperLaw:
    return DamperLaw(kind="skyhook", skyhook=SkyhookParams(mode="clipped", c_sky=50e3))


class RigConfig(_Section):
    """The rig node: which backend produces F_ss, and the damper's semi-active law.

    ``virtual``: the modified Dahl MR damper (``[damper]``) driven by the actuator's motion,
    its current set by ``law``. The default is the continuous (clipped) skyhook; the on-off
    skyhook's bang-bang current makes a hybrid run very sensitive to the actuator's tracking
    error (see bench/accuracy.py).
    """

    backend: Literal["virtual", "udp", "openfresco"] = Field(
        "virtual",
        description=(
            "rig backend (daemon/rig, `rths rig list`): 'virtual' plant model + Dahl damper; "
            "'udp', 'openfresco' bridges to a real actuator and damper"
        ),
    )
    law: DamperLaw = Field(
        default_factory=_default_law,
        description="front damper law: passive, constant_current or skyhook (with its params)",
    )
    load_cell: LoadCellParams = LoadCellParams()
    law_timing: Literal["same_step", "causal"] | None = Field(
        None,
        description=(
            "what the law sees: 'same_step' the stroke x_m(k) of the step it sets the current "
            "for (virtual only: the dataset's convention); 'causal' only measurements up to "
            "k-1, extrapolated (what a hardware rig allows); None: same_step for virtual, "
            "causal for udp/openfresco"
        ),
    )
    udp: UdpSettings = UdpSettings()
    openfresco: OpenFrescoSettings = OpenFrescoSettings()
    interlock: InterlockLimits = InterlockLimits()

    @model_validator(mode="after")
    def _law_fits_rig(self) -> RigConfig:
        law = self.law
        # errors of the shape daemon.config.root.field_errors reports by their own location
        if self.backend != "virtual" and law.kind == "passive":
            raise PydanticCustomError(
                "cross_field",
                "{reason}",
                {
                    "location": "rig.law.kind",
                    "value": law.kind,
                    "reason": f"a passive law replaces the MR damper by a linear one; the "
                    f"'{self.backend}' backend drives the real damper's current "
                    "(use skyhook or constant_current)",
                },
            )
        if self.law_timing == "same_step" and self.backend != "virtual":
            raise PydanticCustomError(
                "cross_field",
                "{reason}",
                {
                    "location": "rig.law_timing",
                    "value": self.law_timing,
                    "reason": f"a '{self.backend}' rig answers x_m(k) only with the command "
                    "that already carries the current: use 'causal' (or leave it unset)",
                },
            )
        if self.law_timing == "causal" and law.kind == "passive":
            raise PydanticCustomError(
                "cross_field",
                "{reason}",
                {
                    "location": "rig.law_timing",
                    "value": self.law_timing,
                    "reason": "a passive law sets no current, so it has no timing",
                },
            )
        top = {"skyhook": law.skyhook.current_max, "constant_current": law.current}.get(
            law.kind, 0.0
        )
        if top > self.interlock.current_max_a:
            raise PydanticCustomError(
                "cross_field",
                "{reason}",
                {
                    "location": "rig.interlock.current_max_a",
                    "value": self.interlock.current_max_a,
                    "reason": f"below the {top:g} A the law commands: every saturated command "
                    "would trip the current interlock",
                },
            )
        return self


class RtConfig(_Section):
    """Real-time hygiene of each process; each is optional and reported as applied or not."""

    gc: Literal["enabled", "freeze", "freeze_disable"] = Field(
        "freeze_disable",
        description="after start-up: leave the collector on, gc.freeze(), or freeze and disable",
    )
    torch_threads: Annotated[int, Field(ge=1, le=64)] | None = Field(
        1, description="torch intra- and inter-op threads; None: leave torch's default"
    )
    affinity: dict[NodeName, list[Annotated[int, Field(ge=0)]]] = Field(
        default_factory=dict,
        description="CPU cores per process, e.g. {numerical = [1]}; absent: any core",
    )
    fifo_priority: Annotated[int, Field(ge=1, le=99)] | None = Field(
        None,
        description="SCHED_FIFO priority of every loop process (needs CAP_SYS_NICE); None: off",
    )
    mlockall: bool = Field(
        False, description="lock the processes' memory (mlockall; needs CAP_IPC_LOCK)"
    )
    switch_interval_s: Positive | None = Field(
        0.0005, description="sys.setswitchinterval: longest GIL hold between threads (s)"
    )


class RecordConfig(_Section):
    """Where and how the supervisor writes the MCAP log of a run."""

    enabled: bool = Field(True, description="write an MCAP log")
    path: str = Field(
        "runs/{run_id}.mcap", description="log file; {run_id} is replaced by the run's id"
    )
