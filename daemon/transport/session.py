"""Zenoh sessions of the loop: one config builder, one publisher factory, one port check.

After zenoh-python's examples: a plain :func:`zenoh_config` from the ``[zenoh]`` section, and
``with open_session(conf) as session``. Defaults keep a bench private: peer mode, listening on
loopback only, multicast scouting off (peers find each other by gossip over the sessions they
open). Loop messages go out express (no batching) at real-time priority.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import socket
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import Any

from daemon.errors import ExitCode, InputError, RthsError
from daemon.transport.settings import ZenohConfig

__all__ = [
    "ZENOH_RUNTIMES",
    "PortInUseError",
    "SessionOpenError",
    "check_listen_free",
    "loop_publisher",
    "open_session",
    "resolve_listen",
    "set_runtime_env",
    "zenoh_config",
]


ZENOH_RUNTIMES: tuple[str, ...] = ("app", "acc", "tx", "rx", "net")
"""Zenoh's tokio runtimes (``zenoh_runtime::ZRuntime``): application, acceptor, transmit,
receive, network. Each sized to one worker a process has a handful of threads instead of
dozens, and a message's hand-overs land on threads that are already awake."""


class PortInUseError(InputError):
    """A listen endpoint's port is taken by another process."""


def set_runtime_env(cfg: ZenohConfig) -> None:
    """Size Zenoh's runtimes (``ZENOH_RUNTIME``) before the first session of a process.

    A value already in the environment wins.
    """
    if cfg.runtime_threads is not None and "ZENOH_RUNTIME" not in os.environ:
        n = cfg.runtime_threads
        runtimes = ",".join(f"{name}:(worker_threads:{n})" for name in ZENOH_RUNTIMES)
        os.environ["ZENOH_RUNTIME"] = f"({runtimes})"


def zenoh_config(cfg: ZenohConfig, listen: Iterable[str], connect: Iterable[str] = ()) -> Any:
    """A ``zenoh.Config`` for one process of the loop.

    Every process also connects to ``cfg.routers`` and, when there are routers, fails to open
    after ``cfg.connect_timeout_s`` without them; in client mode it listens on nothing and
    connects to the routers only. TLS and access control come from
    :func:`daemon.transport.security.apply_security`.
    """
    import zenoh

    from daemon.transport.security import apply_security

    if cfg.mode == "client":
        listen, connect = [], cfg.routers
    else:
        connect = list(dict.fromkeys([*connect, *cfg.routers]))
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(cfg.mode))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(cfg.multicast_scouting))
    if cfg.routers:
        conf.insert_json5("connect/timeout_ms", json.dumps(round(cfg.connect_timeout_s * 1e3)))
        conf.insert_json5("connect/exit_on_failure", "true")
    if cfg.lowlatency:
        conf.insert_json5("transport/unicast/lowlatency", "true")
        conf.insert_json5("transport/unicast/qos/enabled", "false")
    apply_security(conf, cfg)
    return conf


class SessionOpenError(RthsError):
    """The Zenoh session could not be opened (a router unreachable, an endpoint refused)."""

    exit_code = ExitCode.STARTUP_FAILURE


def _close(session: Any) -> None:
    with contextlib.suppress(Exception):  # already closed, or the runtime is going down
        session.close()


@contextmanager
def open_session(conf: Any, close_timeout_s: float = 5.0) -> Iterator[Any]:
    """``with open_session(conf) as session``: a Zenoh session closed on exit, within a bound.

    The close runs on a helper thread and is waited for at most ``close_timeout_s``: a close
    that hangs (a node told to stop while its supervisor is unreachable can wait on it) is
    logged and left to the process exit, so shutdown stays bounded.

    Raises
    ------
    SessionOpenError
        Zenoh refused to open it (the message names the endpoints).
    """
    import zenoh

    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        text = str(exc).split(" at /", 1)[0]  # drop the Rust source location
        raise SessionOpenError(f"could not open the Zenoh session: {text}") from None
    try:
        yield session
    finally:
        closer = threading.Thread(target=_close, args=(session,), daemon=True)
        closer.start()
        closer.join(close_timeout_s)
        if closer.is_alive():
            logging.getLogger("rths.zenoh").warning(
                "the Zenoh session did not close within %.0f s; leaving it to the process exit",
                close_timeout_s,
            )


def loop_publisher(session: Any, key: str, cfg: ZenohConfig) -> Any:
    """A publisher for loop messages on ``key``: express, at the configured priority."""
    import zenoh

    prio = {
        "real_time": zenoh.Priority.REAL_TIME,
        "interactive_high": zenoh.Priority.INTERACTIVE_HIGH,
        "interactive_low": zenoh.Priority.INTERACTIVE_LOW,
        "data_high": zenoh.Priority.DATA_HIGH,
        "data": zenoh.Priority.DATA,
    }[cfg.priority]
    cc = (
        zenoh.CongestionControl.BLOCK
        if cfg.congestion_control == "block"
        else zenoh.CongestionControl.DROP
    )
    return session.declare_publisher(key, priority=prio, express=cfg.express, congestion_control=cc)


def _split(endpoint: str) -> tuple[str, str, int] | None:
    """(protocol, host, port) of a tcp/udp endpoint, or None for other kinds."""
    proto, _, addr = endpoint.partition("/")
    addr = addr.split("#", 1)[0]
    if proto not in ("tcp", "udp", "tls") or ":" not in addr:
        return None
    host, _, port = addr.rpartition(":")
    host = host.strip("[]")
    try:
        return proto, host, int(port)
    except ValueError:
        return None


def _family(host: str) -> socket.AddressFamily:
    return socket.AF_INET6 if ":" in host else socket.AF_INET


def check_listen_free(endpoints: Iterable[str]) -> None:
    """Raise :class:`PortInUseError` if a fixed tcp/tls/udp listen port is taken (0 is skipped)."""
    for ep in endpoints:
        parts = _split(ep)
        if parts is None or parts[2] == 0:
            continue
        proto, host, port = parts
        kind = socket.SOCK_DGRAM if proto == "udp" else socket.SOCK_STREAM
        with socket.socket(_family(host), kind) as s:
            if kind == socket.SOCK_STREAM:  # as a listener does: TIME_WAIT is not "in use"
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((host, port))
            except OSError as exc:
                raise PortInUseError(
                    f"zenoh.listen endpoint {ep}: port {port} is in use or not bindable "
                    f"({exc.strerror}); stop the other process or choose another port"
                ) from None


def resolve_listen(endpoints: Iterable[str]) -> list[str]:
    """The endpoints with each tcp/tls/udp port 0 replaced by a port free right now."""
    out = []
    for ep in endpoints:
        parts = _split(ep)
        if parts is None or parts[2] != 0:
            out.append(ep)
            continue
        proto, host, _ = parts
        kind = socket.SOCK_DGRAM if proto == "udp" else socket.SOCK_STREAM
        with socket.socket(_family(host), kind) as s:
            s.bind((host, 0))
            port = s.getsockname()[1]
        shown = f"[{host}]" if ":" in host else host
        out.append(f"{proto}/{shown}:{port}")
    return out
