"""Transport checks a process runs before it opens a Zenoh session, so nothing is half-started.

:func:`check_transport` refuses bad TLS files (:func:`~daemon.transport.certs.check_tls_files`)
and routers that cannot be reached (a plain TCP connect to each, retried for
``zenoh.connect_timeout_s``), with one clear message each. ``rths run`` calls it in its
preflight, before any node process starts; ``rths node`` and ``rths router`` before anything
else.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

from daemon.errors import ExitCode, RthsError
from daemon.transport.security import endpoint_host

if TYPE_CHECKING:
    from daemon.transport.settings import ZenohConfig

__all__ = ["RouterUnreachableError", "check_transport", "probe_endpoint"]


class RouterUnreachableError(RthsError):
    """No configured Zenoh router answered at start."""

    exit_code = ExitCode.STARTUP_FAILURE


def probe_endpoint(endpoint: str, timeout_s: float = 1.0) -> str | None:
    """Try a TCP connection to a ``tcp/`` or ``tls/`` endpoint; None if it answered, else why.

    Other protocols (udp, quic, unix sockets) are not probed (None).
    """
    proto = endpoint.partition("/")[0]
    if proto not in ("tcp", "tls"):
        return None
    host = endpoint_host(endpoint)
    addr = endpoint.partition("/")[2].split("#", 1)[0]
    try:
        port = int(addr.rpartition(":")[2])
    except ValueError:
        return f"no port in {endpoint}"
    if host is None:
        return f"no host in {endpoint}"
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return None
    except OSError as exc:
        return exc.strerror or str(exc) or type(exc).__name__


def _check_routers(cfg: ZenohConfig, deadline_s: float | None) -> None:
    if not cfg.routers:
        return
    end = time.monotonic() + (cfg.connect_timeout_s if deadline_s is None else deadline_s)
    while True:
        why = {ep: probe_endpoint(ep, 0.5) for ep in cfg.routers}
        if any(v is None for v in why.values()):
            return
        if time.monotonic() >= end:
            break
        time.sleep(0.2)
    lines = "; ".join(f"{ep}: {reason}" for ep, reason in why.items())
    raise RouterUnreachableError(
        f"no Zenoh router reachable within {cfg.connect_timeout_s:g} s (zenoh.routers: "
        f"{lines}); start one with `rths router --listen ENDPOINT` (or the rths-router unit) "
        "and check the address and the firewall"
    )


def check_transport(
    cfg: ZenohConfig, listen: Sequence[str] = (), *, routers_timeout_s: float | None = None
) -> None:
    """Refuse to start on bad TLS files or unreachable routers (see the module docstring).

    Parameters
    ----------
    cfg
        The ``[zenoh]`` section.
    listen
        The endpoints this process will listen on (checked against its certificate).
    routers_timeout_s
        How long to keep trying the routers; ``cfg.connect_timeout_s`` if None.

    Raises
    ------
    ConfigError
        A TLS file is missing, expired, mismatched (exit 2).
    RouterUnreachableError
        No router answered (exit 3).
    InputError
        TLS is on and the ``cryptography`` package is missing (exit 2).
    """
    if cfg.tls.enabled:
        from daemon.transport.certs import check_tls_files

        check_tls_files(cfg.tls, [] if cfg.mode == "client" else list(listen))
    _check_routers(cfg, routers_timeout_s)
