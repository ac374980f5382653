"""Shared fixtures of the rig tests: one numerical substructure (its bridge takes seconds to
build), an emulator on a loopback thread, and configs pointing a bridge at it."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from daemon.config.root import RthsConfig, config_from_mapping
from daemon.loop.steps import PhysicsBackend
from daemon.rig.emulator import RigEmulator


@pytest.fixture(scope="session")
def numerical() -> PhysicsBackend:
    """The default physics substructure (reset by every chain that uses it)."""
    return PhysicsBackend(RthsConfig())


def _bridge_config(protocol: str, port: int, **extra: Any) -> RthsConfig:
    rig: dict[str, Any] = {
        "backend": protocol,
        protocol: {"port": port, "reply_timeout_ms": extra.pop("reply_timeout_ms", 50.0)},
    }
    rig.update(extra.pop("rig", {}))
    return config_from_mapping({"rig": rig, **extra})


@pytest.fixture
def bridge_config() -> Any:
    """``bridge_config(protocol, port, reply_timeout_ms=50, rig={...}, **sections)``: the
    default config with ``rig.backend = protocol`` aimed at ``127.0.0.1:port``."""
    return _bridge_config


@pytest.fixture
def emulator(request: pytest.FixtureRequest) -> Iterator[RigEmulator]:
    """An emulator serving on a thread; ``request.param`` = protocol (default udp)."""
    protocol = getattr(request, "param", "udp")
    emu = RigEmulator(RthsConfig(), protocol, watchdog_s=5.0)
    emu.start_thread()
    try:
        yield emu
    finally:
        emu.stop()
