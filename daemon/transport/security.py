"""The Zenoh configuration keys of ``[zenoh.tls]`` / ``[zenoh.access_control]``, and what
listens where.

Zenoh 1.x keys (checked against eclipse-zenoh's DEFAULT_CONFIG.json5 and its ACL tests):
``transport/link/tls/{root_ca_certificate, listen_certificate, listen_private_key,
connect_certificate, connect_private_key, enable_mtls, verify_name_on_connect,
close_link_on_expiration}``, ``transport/link/protocols`` (the protocol whitelist) and
``access_control`` (``enabled``, ``default_permission``, ``rules``, ``subjects`` matched by
``cert_common_names``, ``policies``).

:func:`listening_sockets` reads ``/proc/<pid>/net/tcp*`` to show which addresses a process
really listens on, for the tests and ``rths doctor``.
"""

from __future__ import annotations

import ipaddress
import json
import os
import socket
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from daemon.transport.settings import ZenohConfig

__all__ = [
    "ACL_MESSAGES",
    "RUN_KEY_EXPRS",
    "ListeningSocket",
    "access_control_json",
    "apply_security",
    "endpoint_host",
    "is_loopback_endpoint",
    "listening_sockets",
    "non_loopback",
    "security_keys",
]

ACL_MESSAGES: tuple[str, ...] = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)
"""Every message kind of Zenoh 1.x's access control (the rths processes use them all)."""

RUN_KEY_EXPRS: tuple[str, ...] = ("rths/**", "rths_replay/**")
"""The keys a bench's processes use: live runs and replays (messages/keys.py)."""


def endpoint_host(endpoint: str) -> str | None:
    """The host of ``PROTO/HOST:PORT`` (brackets of an IPv6 address removed), or None."""
    _, sep, addr = endpoint.partition("/")
    if not sep:
        return None
    addr = addr.split("#", 1)[0].split("?", 1)[0]
    if ":" not in addr:
        return None
    host = addr.rpartition(":")[0].strip("[]")
    return host or None


def _is_loopback_host(host: str) -> bool:
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def is_loopback_endpoint(endpoint: str) -> bool:
    """True if the endpoint only reaches this machine (127.0.0.0/8, ::1, localhost, unix)."""
    proto = endpoint.partition("/")[0]
    if proto.startswith("unixsock"):
        return True
    host = endpoint_host(endpoint)
    return host is not None and _is_loopback_host(host)


def non_loopback(endpoints: Iterable[str]) -> list[str]:
    """The endpoints that reach beyond this machine."""
    return [ep for ep in endpoints if not is_loopback_endpoint(ep)]


def access_control_json(common_names: Iterable[str]) -> dict[str, Any]:
    """Zenoh's ``access_control`` block: deny all; the listed CNs may use the run keys."""
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
            {
                "id": "rths-run-keys",
                "messages": list(ACL_MESSAGES),
                "flows": ["ingress", "egress"],
                "permission": "allow",
                "key_exprs": list(RUN_KEY_EXPRS),
            }
        ],
        "subjects": [{"id": "bench", "cert_common_names": list(common_names)}],
        "policies": [{"id": "bench", "rules": ["rths-run-keys"], "subjects": ["bench"]}],
    }


def security_keys(cfg: ZenohConfig) -> dict[str, str]:
    """Zenoh config path → JSON value for the TLS and access-control settings (empty if off)."""
    out: dict[str, str] = {}
    tls = cfg.tls
    if tls.enabled:
        ca, cert, key = (str(p) for p in (tls.ca_certificate, tls.certificate, tls.private_key))
        out["transport/link/protocols"] = json.dumps(["tls"])
        out["transport/link/tls"] = json.dumps(
            {
                "root_ca_certificate": ca,
                "listen_certificate": cert,
                "listen_private_key": key,
                "connect_certificate": cert,
                "connect_private_key": key,
                "enable_mtls": tls.mutual,
                "verify_name_on_connect": tls.verify_name,
                "close_link_on_expiration": tls.close_link_on_expiration,
            }
        )
    if cfg.access_control.enabled:
        out["access_control"] = json.dumps(access_control_json(cfg.access_control.common_names))
    return out


def apply_security(conf: Any, cfg: ZenohConfig) -> None:
    """Insert the TLS and access-control keys of ``cfg`` into a ``zenoh.Config``."""
    for path, value in security_keys(cfg).items():
        conf.insert_json5(path, value)


# -- what listens where -------------------------------------------------------------------------


@dataclass(frozen=True)
class ListeningSocket:
    """A TCP socket in LISTEN state."""

    family: str
    host: str
    port: int

    @property
    def loopback(self) -> bool:
        return ipaddress.ip_address(self.host).is_loopback

    def __str__(self) -> str:
        return f"[{self.host}]:{self.port}" if ":" in self.host else f"{self.host}:{self.port}"


def _hex_addr(text: str, family: str) -> tuple[str, int]:
    addr, port = text.split(":")
    raw = bytes.fromhex(addr)
    if family == "tcp":
        host = socket.inet_ntop(socket.AF_INET, raw[::-1])
    else:  # four little-endian 32-bit words
        words = b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4))
        host = socket.inet_ntop(socket.AF_INET6, words)
    return host, int(port, 16)


def _socket_inodes(pid: int) -> set[str]:
    out = set()
    fd_dir = f"/proc/{pid}/fd"
    for fd in os.listdir(fd_dir):
        try:
            target = os.readlink(f"{fd_dir}/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            out.add(target[8:-1])
    return out


def listening_sockets(pid: int) -> list[ListeningSocket]:
    """The TCP sockets process ``pid`` listens on (Linux ``/proc``; needs rights on the pid)."""
    inodes = _socket_inodes(pid)
    found: list[ListeningSocket] = []
    for family in ("tcp", "tcp6"):
        try:
            with open(f"/proc/{pid}/net/{family}", encoding="ascii") as f:
                lines = f.read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            parts = line.split()
            if len(parts) < 10 or parts[3] != "0A":  # 0A: TCP_LISTEN
                continue
            if parts[9] not in inodes:
                continue
            host, port = _hex_addr(parts[1], family)
            found.append(ListeningSocket(family, host, port))
    return found
