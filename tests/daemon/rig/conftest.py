"""Shared fixtures of the rig tests: one numerical substructure (its bridge takes seconds to
build), an emulator on a loopback thread, and configs pointing a bridge at it.

A *variant* is a bridge and the server it talks to: ``udp`` (the rths protocol),
``openfresco`` (GenericTCP over TCP), ``openfresco-udp`` (ECGenericTCP -udp) and ``labview``
(GenericTCP over UDP to a server with a fixed disp + force layout that puts its own clock in the
daq time and measures no velocity, as LabVIEW and xPC servers do).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from daemon.config.root import RthsConfig, config_from_mapping
from daemon.loop.steps import PhysicsBackend
from daemon.rig.emulator import RigEmulator

VARIANTS: dict[str, dict[str, Any]] = {
    "udp": {"protocol": "udp"},
    "openfresco": {"protocol": "openfresco"},
    "openfresco-udp": {"protocol": "openfresco", "transport": "udp"},
    "labview": {
        "protocol": "openfresco",
        "transport": "udp",
        "daq_time": "clock",
        "daq_vectors": ("disp", "force", "time"),
        "daq": {"v_m": "none"},
    },
}


@pytest.fixture(scope="session")
def numerical() -> PhysicsBackend:
    """The default physics substructure (reset by every chain that uses it)."""
    return PhysicsBackend(RthsConfig())


def _openfresco_settings(variant: str) -> dict[str, Any]:
    v = VARIANTS[variant]
    out: dict[str, Any] = {}
    if "transport" in v:
        out["transport"] = v["transport"]
    if "daq" in v:
        out["daq"] = dict(v["daq"])
    return out


def _bridge_config(variant: str, port: int, **extra: Any) -> RthsConfig:
    protocol = VARIANTS[variant]["protocol"]
    own: dict[str, Any] = {"port": port, "reply_timeout_ms": extra.pop("reply_timeout_ms", 50.0)}
    if protocol == "openfresco":
        own.update(_openfresco_settings(variant))
    rig: dict[str, Any] = {"backend": protocol, protocol: own}
    for key, value in extra.pop("rig", {}).items():
        if key == protocol and isinstance(value, dict):
            own.update(value)
        else:
            rig[key] = value
    return config_from_mapping({"rig": rig, **extra})


@pytest.fixture
def bridge_config() -> Any:
    """``bridge_config(variant, port, reply_timeout_ms=50, rig={...}, **sections)``: the
    default config with the variant's backend aimed at ``127.0.0.1:port``."""
    return _bridge_config


def make_emulator(variant: str, **kw: Any) -> RigEmulator:
    """An emulator playing the variant's server (not started), port 0."""
    v = VARIANTS[variant]
    cfg = config_from_mapping({"rig": {"openfresco": _openfresco_settings(variant)}})
    opts: dict[str, Any] = {}
    if v["protocol"] == "openfresco":
        opts["openfresco_transport"] = v.get("transport", "tcp")
        opts["daq_time"] = v.get("daq_time", "echo")
        if "daq_vectors" in v:
            opts["daq_vectors"] = v["daq_vectors"]
    return RigEmulator(cfg, v["protocol"], port=0, **opts, **kw)


@pytest.fixture
def emulator(request: pytest.FixtureRequest) -> Iterator[RigEmulator]:
    """An emulator serving on a thread; ``request.param`` = variant (default udp)."""
    variant = getattr(request, "param", "udp")
    emu = make_emulator(variant, watchdog_s=5.0)
    emu.variant = variant  # type: ignore[attr-defined]
    emu.start_thread()
    try:
        yield emu
    finally:
        emu.stop()
