"""The ``[zenoh]`` section: how the processes of a bench reach each other, with its
``[zenoh.tls]`` and ``[zenoh.access_control]`` (TLS links, and who may join a bench's keys).

TLS and access control are off by default: a default bench listens on loopback only (``[zenoh]``),
where the operating system's users are the boundary. A bench whose processes run on several machines
turns both on (deploy/README.md, "Multi-host"): every link is TLS with mutual authentication against
the bench's CA, and the access control admits only the certificate common names listed, on the run
keys (``rths/**``, ``rths_replay/**``) and nothing else.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator
from pydantic_core import PydanticCustomError

from substructures.params import Params, Positive

__all__ = ["AccessControlConfig", "TlsConfig", "ZenohConfig", "endpoint_errors"]


class TlsConfig(Params):
    """TLS on every Zenoh link of this process (``transport/link/tls``).

    With ``enabled``, every endpoint must be ``tls/HOST:PORT`` and Zenoh accepts no other
    protocol (``transport/link/protocols = ["tls"]``). The files are PEM; ``rths certs
    generate`` writes an example set. Relative paths are taken from the working directory.
    Before a session opens, rths checks that the files exist, parse, belong together and are
    within their validity dates, and refuses to start otherwise.
    """

    enabled: bool = Field(False, description="TLS on every link (endpoints tls/HOST:PORT)")
    ca_certificate: Path | None = Field(
        None, description="PEM certificate of the bench's CA, which signed every peer's"
    )
    certificate: Path | None = Field(
        None, description="PEM certificate of this process (listen and connect side)"
    )
    private_key: Path | None = Field(
        None, description="PEM private key of `certificate` (unencrypted; keep it mode 0600)"
    )
    mutual: bool = Field(
        True, description="mutual TLS: a listener also checks the connecting side's certificate"
    )
    verify_name: bool = Field(
        True,
        description="check that a peer's certificate names the host it is reached at (SAN)",
    )
    close_link_on_expiration: bool = Field(
        True, description="close a link when the peer's certificate expires"
    )
    expiry_warning_days: float = Field(
        30.0,
        ge=0,
        le=3650.0,
        description="`rths doctor` warns this long before a certificate expires (d)",
    )

    @model_validator(mode="after")
    def _files_when_enabled(self) -> TlsConfig:
        if self.enabled:
            missing = [
                n
                for n in ("ca_certificate", "certificate", "private_key")
                if getattr(self, n) is None
            ]
            if missing:
                raise ValueError(f"TLS is enabled but {', '.join(missing)} not given")
        return self


class AccessControlConfig(Params):
    """Zenoh access control (``access_control``): deny by default, admit listed certificates.

    The peers whose TLS certificate has one of ``common_names`` may publish, subscribe, query
    and declare liveliness on this bench's keys (``rths/**``, ``rths_replay/**``); anything
    else, and any other peer, is denied. Needs mutual TLS (``[zenoh.tls]``), which is how a
    peer's common name is known.
    """

    enabled: bool = Field(False, description="deny every peer but those listed")
    common_names: list[str] = Field(
        default_factory=list,
        description="certificate common names (CN) admitted, e.g. the names given to "
        "`rths certs generate --name`",
    )

    @field_validator("common_names")
    @classmethod
    def _names(cls, v: list[str]) -> list[str]:
        for n in v:
            if not n or n != n.strip():
                raise ValueError(f"common name {n!r} is empty or has surrounding blanks")
        return v

    @model_validator(mode="after")
    def _some_names(self) -> AccessControlConfig:
        if self.enabled and not self.common_names:
            raise ValueError("access control is enabled but common_names is empty")
        return self


class ZenohConfig(Params):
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
        description="worker threads of each Zenoh runtime (app, acc, tx, rx, net) per process "
        "(ZENOH_RUNTIME)",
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
        problems = endpoint_errors(self)
        if self.mode == "client" and not self.routers:
            problems.insert(0, ("zenoh.routers", [], "client mode needs at least one router"))
        if self.lowlatency and self.mode == "peer":
            problems.insert(
                0,
                (
                    "zenoh.lowlatency",
                    True,
                    "Zenoh's low-latency transport does not hold the loop's peer mesh together: "
                    "when two peers' duplicate links are resolved, the closing one withdraws a "
                    "liveliness token the kept one has just declared again (node up, up again, "
                    "vanished 2 ms later: the run faults at step 0); leave it off in peer mode",
                ),
            )
        if problems:  # reported at their own location by daemon.config.root.field_errors
            location, value, reason = problems[0]
            raise PydanticCustomError(
                "cross_field", "{reason}", {"location": location, "value": value, "reason": reason}
            )
        return self


def endpoint_errors(cfg: ZenohConfig) -> list[tuple[str, object, str]]:
    """(location, value, reason) for every endpoint the security settings forbid.

    With TLS on, every endpoint (listen, node_listen, connect, routers) must be ``tls/``; the
    access control needs mutual TLS, which is how a peer's certificate name is known.
    """
    out: list[tuple[str, object, str]] = []
    tls = cfg.tls
    if tls.enabled:
        groups = {
            "zenoh.listen": cfg.listen,
            "zenoh.node_listen": cfg.node_listen,
            "zenoh.connect": cfg.connect or [],
            "zenoh.routers": cfg.routers,
        }
        for loc, eps in groups.items():
            bad = [ep for ep in eps if not ep.startswith("tls/")]
            if bad:
                out.append(
                    (loc, bad, "TLS is enabled: every endpoint must be tls/HOST:PORT "
                     "(Zenoh then refuses any other protocol)")
                )  # fmt: skip
    acl = cfg.access_control
    if acl.enabled and not (tls.enabled and tls.mutual):
        out.append(
            (
                "zenoh.access_control.enabled",
                True,
                "access control admits peers by their certificate name: it needs "
                "[zenoh.tls] enabled = true and mutual = true",
            )
        )
    return out
