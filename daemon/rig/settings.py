"""The ``[rig]`` section: the backend, the damper's law, the load cell, the backends' own
settings (``[rig.udp]``, ``[rig.openfresco]``) and the interlocks (``[rig.interlock]``).

Frozen pydantic models with unknown fields refused; each field's description states its unit
and is what ``rths rig list`` prints. :class:`RigConfig` is composed into
:class:`~daemon.config.root.RthsConfig`; its ``backend`` string chooses the backend among
:data:`BACKEND_NAMES`, the names of :mod:`daemon.rig.registry`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator
from pydantic_core import PydanticCustomError

from messages import openfresco, rig_udp
from substructures.params import DamperLaw, LoadCellParams, Params, SkyhookParams

__all__ = [
    "BACKENDS",
    "BACKEND_NAMES",
    "BackendInfo",
    "InterlockLimits",
    "OpenFrescoControl",
    "OpenFrescoDaq",
    "OpenFrescoSettings",
    "RigConfig",
    "UdpSettings",
    "VirtualSettings",
]

Port = Annotated[int, Field(ge=1, le=65535)]


class InterlockLimits(Params):
    """Limits every rig backend enforces before anything is sent, and on what it measures.

    A command beyond a limit (or not finite) is never sent, neither clipped: the backend trips,
    reports the event with its reason and value, and ramps the actuator to neutral with zero
    current (safe stop). A measurement beyond a limit trips it the same way. The watchdog trips
    after ``watchdog_steps`` consecutive steps without a valid reply.

    A safe stop is done only when the rig's own measurements confirm it: after the ramp, a
    reply with |x_m| within ``neutral_tolerance_m`` of neutral and a reported coil current of at
    most ``current_zero_a``, within ``safe_stop_confirm_s``; otherwise it is a fault ("safe stop
    unconfirmed") with the last measured state.
    """

    stroke_max_m: float = Field(
        0.05, gt=0, le=1.0, description="largest |u_c| commanded and |x_m| measured (m)"
    )
    velocity_max_m_s: float = Field(
        1.0,
        gt=0,
        le=100.0,
        description="largest |Δu_c|/dt commanded and |v_m| measured (m/s)",
    )
    force_max_n: float = Field(
        20e3, gt=0, le=1e7, description="largest |F| measured by the load cell (N)"
    )
    current_max_a: float = Field(
        2.0, gt=0, le=100.0, description="largest coil current commanded (A); at least the law's"
    )
    watchdog_steps: int = Field(
        5, ge=1, le=10_000, description="consecutive steps without a valid reply before a trip (-)"
    )
    neutral_tolerance_m: float = Field(
        0.5e-3,
        gt=0,
        le=0.1,
        description="safe stop confirmed once the measured |x_m| is within this of neutral (m)",
    )
    current_zero_a: float = Field(
        0.02,
        gt=0,
        le=10.0,
        description="safe stop confirmed only while the coil current the rig reports is at "
        "most this (A)",
    )
    safe_stop_confirm_s: float = Field(
        0.5,
        gt=0,
        le=60.0,
        description="after the ramp, time the measurements have to confirm the safe stop, "
        "else a fault 'safe stop unconfirmed' (s)",
    )


class VirtualSettings(Params):
    """The ``virtual`` backend has no settings of its own.

    Its actuator is the ``[controller.actuator]`` plant, its damper the ``[damper]`` model under
    ``rig.law``, its load cell ``rig.load_cell``.
    """


class UdpSettings(Params):
    """The ``udp`` bridge: the rths rig protocol over UDP (deploy/udp-protocol.md)."""

    host: str = Field("127.0.0.1", min_length=1, description="the rig's address (IPv4 or name)")
    port: Port = Field(rig_udp.DEFAULT_PORT, description="the rig's UDP port")
    bind_host: str = Field(
        "127.0.0.1", min_length=1, description="local address the bridge binds to"
    )
    bind_port: Annotated[int, Field(ge=0, le=65535)] = Field(
        0, description="local UDP port (0: any free port)"
    )
    reply_timeout_ms: float = Field(
        1.5,
        gt=0,
        le=1000.0,
        description="wait for a step's reply at most this long (ms): a target sampling at "
        "1 kHz answers within one sample plus the network",
    )
    probe_timeout_s: float = Field(
        1.0,
        gt=0,
        le=60.0,
        description="at configure, wait this long for the rig to answer a probe (s); no "
        "answer: the run does not start (exit 3)",
    )


def _channel(v: str) -> str:
    try:
        openfresco.parse_channel(v)
    except ValueError as exc:
        raise PydanticCustomError("channel", "{reason}", {"reason": str(exc)}) from None
    return v


class OpenFrescoControl(Params):
    """Where rths puts its commands in a GenericTCP setTrialResponse record.

    Each value is a control vector (disp, vel, accel, force, time) with an optional element
    index (``force[1]``), or ``none``; the sizes sent to the server follow from the map.
    """

    u_c: str = Field("disp", description="control channel of the actuator command u_c (m)")
    current: str = Field(
        "force",
        description="control channel of the damper coil current (A; a server that reads it "
        "as a force would act on amperes as newtons); none: not sent",
    )
    time: str = Field(
        "time", description="control channel of the step time t_k (s); none: not sent"
    )

    _check = field_validator("u_c", "current", "time")(_channel)


class OpenFrescoDaq(Params):
    """Where rths reads its measurements in a GenericTCP getDaqResponse answer."""

    x_m: str = Field("disp", description="daq channel of the measured displacement x_m (m)")
    v_m: str = Field(
        "vel",
        description="daq channel of the measured velocity v_m (m/s); none: derived from x_m "
        "(second-order backward difference)",
    )
    force: str = Field("force", description="daq channel of the damper force F (N)")
    current: str = Field(
        "none",
        description="daq channel of the coil current in effect (A); none: the server reports "
        "none and the commanded current is taken",
    )
    time: str = Field(
        "time",
        description="daq channel of the server's time (s), compared with t_k only with "
        "check_time; none: not requested",
    )

    _check = field_validator("x_m", "v_m", "force", "current", "time")(_channel)


class OpenFrescoSettings(Params):
    """The ``openfresco`` bridge: OpenFresco's GenericTCP protocol, rths as the client."""

    host: str = Field("127.0.0.1", min_length=1, description="the GenericTCP server's address")
    port: Port = Field(openfresco.DEFAULT_PORT, description="the GenericTCP server's port")
    transport: Literal["tcp", "udp"] = Field(
        "tcp", description="tcp (ECGenericTCP), or udp (ECGenericTCP -udp: OpenSees UDP_Socket)"
    )
    data_size: int = Field(
        openfresco.DEFAULT_DATA_SIZE,
        ge=8,
        le=65536,
        description="doubles per record (OpenFresco's dataSize; at most 1140 over udp) (-)",
    )
    connect_timeout_s: float = Field(
        5.0,
        gt=0,
        le=300.0,
        description="wait this long for the connection and the server's first answer (s)",
    )
    reply_timeout_ms: float = Field(
        1.5,
        gt=0,
        le=1000.0,
        description="wait for a step's daq answer at most this long (ms); a later answer is "
        "recognised by its order and discarded",
    )
    check_time: bool = Field(
        False,
        description="also discard answers whose daq time is not t_k ± dt/2 (for servers that "
        "echo the control time; servers sending their own clock must leave it off)",
    )
    control: OpenFrescoControl = OpenFrescoControl()
    daq: OpenFrescoDaq = OpenFrescoDaq()

    @model_validator(mode="after")
    def _map_fits(self) -> OpenFrescoSettings:
        try:
            self.channel_map()
        except ValueError as exc:
            raise PydanticCustomError(
                "cross_field",
                "{reason}",
                {"location": "rig.openfresco", "value": "channels", "reason": str(exc)},
            ) from None
        if self.check_time and (self.control.time == "none" or self.daq.time == "none"):
            raise PydanticCustomError(
                "cross_field",
                "{reason}",
                {
                    "location": "rig.openfresco.check_time",
                    "value": True,
                    "reason": "needs control.time and daq.time channels to compare",
                },
            )
        if self.transport == "udp" and self.data_size > openfresco.MAX_UDP_RECORD:
            raise PydanticCustomError(
                "cross_field",
                "{reason}",
                {
                    "location": "rig.openfresco.data_size",
                    "value": self.data_size,
                    "reason": f"over udp a record is one datagram: at most "
                    f"{openfresco.MAX_UDP_RECORD} doubles",
                },
            )
        return self

    def channel_map(self) -> openfresco.ChannelMap:
        """The :class:`~messages.openfresco.ChannelMap` of these settings."""
        return openfresco.ChannelMap(
            self.control.model_dump(), self.daq.model_dump(), self.data_size
        )


@dataclass(frozen=True)
class BackendInfo:
    """One rig backend: its name, where its class lives, its settings."""

    name: str
    target: str
    """``module:Class`` of the implementation (imported on use)."""
    settings: type[Params]
    section: str | None
    """Config table of its settings (``rig.udp``), or None."""
    hardware: bool
    """True: a real actuator; the controller's plant model is not used."""
    summary: str


BACKENDS: dict[str, BackendInfo] = {
    b.name: b
    for b in (
        BackendInfo(
            "virtual",
            "daemon.rig.virtual:VirtualRig",
            VirtualSettings,
            None,
            False,
            "plant model [controller.actuator] + Dahl MR damper [damper] + load cell, in process",
        ),
        BackendInfo(
            "udp",
            "daemon.rig.udp:UdpBridge",
            UdpSettings,
            "rig.udp",
            True,
            "real actuator and damper over the rths UDP protocol (deploy/udp-protocol.md)",
        ),
        BackendInfo(
            "openfresco",
            "daemon.rig.openfresco:OpenFrescoBridge",
            OpenFrescoSettings,
            "rig.openfresco",
            True,
            "real actuator and damper behind an OpenFresco GenericTCP server (rths is the client)",
        ),
    )
}
"""Every backend, in the order ``rths rig list`` shows them."""


BACKEND_NAMES: tuple[str, ...] = tuple(BACKENDS)
"""The ``rig.backend`` strings."""
BackendName = Literal[BACKEND_NAMES]  # type: ignore[valid-type]


def _default_law() -> DamperLaw:
    return DamperLaw(kind="skyhook", skyhook=SkyhookParams(mode="clipped", c_sky=50e3))


class RigConfig(Params):
    """The rig: which backend is the actuator and the MR damper, and the damper's law.

    ``virtual``: the actuator plant (``[controller.actuator]``) driving the modified Dahl MR
    damper (``[damper]``), its current set by ``law``, measured by ``load_cell``. The default
    law is the continuous (clipped) skyhook; the on-off skyhook's bang-bang current makes a
    hybrid run very sensitive to the actuator's tracking error (see bench/accuracy.py).
    """

    backend: BackendName = Field(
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
        hardware = BACKENDS[self.backend].hardware
        if hardware and law.kind == "passive":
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
        if self.law_timing == "same_step" and hardware:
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
