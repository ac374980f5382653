"""A Zenoh router from the rths package itself (``rths router``), for multi-host benches.

Zenoh's Python API opens a router with ``mode: "router"`` (processes in client mode that
connect only to it exchange samples and liveliness through it: tests/daemon/transport), so a
bench needs no separate ``zenohd`` binary. The router takes the ``[zenoh]`` section's TLS
and access-control settings, multicast scouting stays off, and it listens on loopback unless
told otherwise. :func:`serve_router` runs it until a stop is requested, reporting the sessions
that come and go.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from daemon.errors import InputError
from daemon.transport.security import apply_security, non_loopback
from daemon.transport.session import check_listen_free, open_session, resolve_listen

if TYPE_CHECKING:
    from daemon.transport.settings import ZenohConfig

__all__ = [
    "DEFAULT_ROUTER_PORT",
    "RouterReport",
    "default_router_listen",
    "router_config",
    "serve_router",
    "sessions",
]

DEFAULT_ROUTER_PORT = 7447
"""Zenoh's conventional router port."""

log = logging.getLogger("rths.router")


def default_router_listen(cfg: ZenohConfig) -> list[str]:
    """Where a router listens when not told: ``zenoh.routers`` if set, else loopback:7447."""
    if cfg.routers:
        return list(cfg.routers)
    proto = "tls" if cfg.tls.enabled else "tcp"
    return [f"{proto}/127.0.0.1:{DEFAULT_ROUTER_PORT}"]


def router_config(cfg: ZenohConfig, listen: Sequence[str], connect: Sequence[str] = ()) -> Any:
    """The ``zenoh.Config`` of a router listening on ``listen`` (and meshing with ``connect``)."""
    import zenoh

    if not listen:
        raise InputError("a router needs at least one --listen endpoint")
    for ep in [*listen, *connect]:
        proto, sep, addr = ep.partition("/")
        if not sep or not proto or not addr:
            raise InputError(f"endpoint {ep!r} is not PROTOCOL/ADDRESS (tcp/127.0.0.1:7447)")
        if cfg.tls.enabled and proto != "tls":
            raise InputError(f"endpoint {ep}: TLS is enabled in [zenoh.tls], use tls/{addr}")
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("router"))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(cfg.multicast_scouting))
    apply_security(conf, cfg)
    return conf


@dataclass
class RouterReport:
    """What a router did: its id, where it listened, the sessions it saw."""

    zid: str = ""
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    tls: bool = False
    access_control: bool = False
    beyond_loopback: list[str] = field(default_factory=list)
    uptime_s: float = 0.0
    sessions_seen: set[str] = field(default_factory=set)
    sessions_now: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {
            "zid": self.zid,
            "listen": self.listen,
            "connect": self.connect,
            "tls": self.tls,
            "access_control": self.access_control,
            "beyond_loopback": self.beyond_loopback,
            "uptime_s": self.uptime_s,
            "sessions_seen": len(self.sessions_seen),
            "sessions_now": self.sessions_now,
        }


def serve_router(
    cfg: ZenohConfig,
    listen: Sequence[str],
    connect: Sequence[str] = (),
    *,
    stop: threading.Event,
    on_ready: Callable[[RouterReport], None] | None = None,
    poll_s: float = 0.5,
) -> RouterReport:
    """Run a router until ``stop`` is set; log each session that joins or leaves.

    Raises
    ------
    PortInUseError, InputError, ConfigError
        Before anything opens: a port in use, a bad endpoint, bad TLS files.
    SessionOpenError
        Zenoh refused the configuration (exit 3).
    """
    from daemon.transport.certs import check_tls_files

    listen = resolve_listen(listen)
    if cfg.tls.enabled:
        check_tls_files(cfg.tls, listen)
    check_listen_free(listen)
    conf = router_config(cfg, listen, connect)
    rep = RouterReport(
        listen=list(listen),
        connect=list(connect),
        tls=cfg.tls.enabled,
        access_control=cfg.access_control.enabled,
        beyond_loopback=non_loopback(listen),
    )
    t0 = time.monotonic()
    with open_session(conf) as session:
        rep.zid = str(session.zid())
        log.info("router %s listening on %s", rep.zid, ", ".join(listen))
        if rep.beyond_loopback and not cfg.tls.enabled:
            log.warning(
                "listening beyond loopback (%s) without TLS: anyone on that network can join",
                ", ".join(rep.beyond_loopback),
            )
        if on_ready is not None:
            on_ready(rep)
        known: dict[str, str] = {}
        while not stop.wait(poll_s):
            now = sessions(session)
            for z in sorted(now.keys() - known.keys()):
                log.info("session %s joined (%s)", z, now[z])
            for z in sorted(known.keys() - now.keys()):
                log.info("session %s left (%s)", z, known[z])
            known = now
            rep.sessions_seen |= set(now)
            rep.sessions_now = len(now)
    rep.uptime_s = time.monotonic() - t0
    return rep


def sessions(session: Any, timeout_s: float = 1.0) -> dict[str, str]:
    """The sessions connected to ``session``: zid → ``client``, ``peer`` or ``router``.

    Read from the admin space (``@/<zid>/session/transport/unicast/*``), which lists clients
    too (``session.info.peers_zid()`` does not).
    """
    out: dict[str, str] = {}
    key = f"@/{session.zid()}/session/transport/unicast/*"
    try:
        for reply in session.get(key, timeout=timeout_s):
            if reply.ok is None:
                continue
            info = json.loads(reply.ok.payload.to_bytes())
            out[str(info.get("zid"))] = str(info.get("whatami", "?"))
    except Exception:  # the admin space is informational; fall back to the peer list
        out = {str(z): "peer" for z in session.info.peers_zid()}
        out.update({str(z): "router" for z in session.info.routers_zid()})
    return out
