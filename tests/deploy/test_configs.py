"""The example configurations in deploy/ load, and keep their promises."""

from __future__ import annotations

from pathlib import Path

from daemon.config.root import load_config
from daemon.transport.security import non_loopback

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


def test_multihost_example_is_tls_with_access_control_through_a_router() -> None:
    cfg = load_config(DEPLOY / "multihost.toml")
    z = cfg.zenoh
    assert z.mode == "client" and z.routers and all(ep.startswith("tls/") for ep in z.routers)
    assert z.tls.enabled and z.tls.mutual and z.tls.verify_name
    assert z.access_control.enabled and "router" in z.access_control.common_names
    assert non_loopback(z.listen) == [] and z.node_listen == []  # client mode: nothing listens
    assert not z.multicast_scouting
    assert cfg.loop.hang_limit <= 25 and cfg.loop.abort_consecutive <= 25  # ≤ 50 ms at 500 Hz
    assert "rig" not in cfg.loop.spawn


def test_every_example_config_loads() -> None:
    for path in sorted(DEPLOY.glob("*.toml")):
        load_config(path)
