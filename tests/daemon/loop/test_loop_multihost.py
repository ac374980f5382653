"""A short RTHS across network namespaces: every node on its own "host", real TCP between them.

The test makes its own namespaces and veth pairs (tests/support/netlab.py: a hub namespace with the
supervisor, one namespace per node, the hub routing between them) and removes them whatever
happens. The run must be clean, every node must listen on its host's address only, and the
recorded run must equal its offline replay (the network changes timing, never values). The
latency the crossing adds against the same run on loopback is measured and reported (printed,
and in bench/multihost.py), not asserted: a shared VM's scheduling noise is larger than it.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from daemon.config.root import RthsConfig, config_from_mapping
from daemon.loop.launcher import run_loop
from tests.support.fault_injection import fault_config
from tests.support.netlab import NetnsLab, run_across, unavailable

pytestmark = pytest.mark.zenoh

WHY = unavailable()
PLACEMENT = {"numerical": "h1", "controller": "h2", "rig": "h3"}


@pytest.mark.skipif(WHY is not None, reason=f"no network namespaces here: {WHY}")
def test_a_run_across_namespaces_over_tcp(
    tmp_path: Path, replays_exactly: Callable[[RthsConfig, Path], int]
) -> None:
    cfg = fault_config(1.5, 100_000)  # 750 steps; the policy loose, this is not about misses
    lab = NetnsLab(tuple(sorted(set(PLACEMENT.values()))))
    with lab:
        assert len(lab.leftovers()) == 4
        across = run_across(lab, cfg, "multihost-1", tmp_path / "across", placement=PLACEMENT)
    assert lab.leftovers() == []  # cleaned up
    s = across.summary
    assert across.exit_code == 0 and s["clean"], (s["message"], across.node_logs)
    assert s["steps"]["ticked"] == s["steps"]["planned"] == 750
    assert set(across.node_codes.values()) == {0}, across.node_codes
    # each node listens on its own host's address, nowhere else
    for node, host in PLACEMENT.items():
        socks = across.sockets.get(node, [])
        assert socks and all(x.startswith(lab.host_ip(host) + ":") for x in socks), (node, socks)
    assert replays_exactly(config_from_mapping(cfg), across.record) == 750
    # the same run on loopback, for the latency the crossing adds
    local = run_loop(config_from_mapping(cfg), record=False)
    assert local.outcome.clean, local.outcome.message
    p50_across = s["latency_us"]["p50"]
    p50_local = float(np.nanmedian(local.outcome.latency_us))
    print(
        json.dumps(
            {
                "step_latency_p50_us": {"across": p50_across, "loopback": p50_local},
                "added_p50_us": p50_across - p50_local,
                "misses": {"across": s["steps"]["misses"], "loopback": local.outcome.misses},
            }
        )
    )
    assert p50_across > 0 and p50_local > 0


@pytest.mark.skipif(WHY is not None, reason=f"no network namespaces here: {WHY}")
def test_a_run_through_a_router_with_tls_and_access_control(
    tmp_path: Path, replays_exactly: Callable[[RthsConfig, Path], int]
) -> None:
    """deploy/multihost.toml's topology: every process a client of `rths router`, mutual TLS,
    access control admitting the bench's certificate name only."""
    pytest.importorskip("cryptography")
    from daemon.transport.certs import generate_certificates

    lab = NetnsLab(("h1", "h2"), net=79)
    hosts = [lab.hub_ip(h) for h in lab.hosts]
    certs = generate_certificates(tmp_path / "certs", ["bench-a"], [*hosts, "127.0.0.1"])
    cert, key = certs.certificates["bench-a"]
    tls = {
        "enabled": True,
        "ca_certificate": str(certs.ca_certificate),
        "certificate": str(cert),
        "private_key": str(key),
    }
    cfg = fault_config(
        1.0,
        100_000,
        zenoh={
            "listen": ["tls/127.0.0.1:0"],
            "node_listen": [],
            "tls": tls,
            "access_control": {"enabled": True, "common_names": ["bench-a"]},
        },
    )
    placement = {"numerical": "h1", "controller": "h2", "rig": "h1"}
    with lab:
        across = run_across(lab, cfg, "multihost-tls-1", tmp_path / "run", placement=placement,
                            router=True)  # fmt: skip
    assert lab.leftovers() == []
    s = across.summary
    assert across.exit_code == 0 and s["clean"], (s["message"], across.node_logs)
    assert s["steps"]["ticked"] == 500 and set(across.node_codes.values()) == {0}
    assert across.sockets == {}  # client mode: no node listens at all
    assert replays_exactly(config_from_mapping(cfg), across.record) == 500


@pytest.mark.skipif(WHY is not None, reason=f"no network namespaces here: {WHY}")
def test_namespaces_are_removed_when_the_run_fails(tmp_path: Path) -> None:
    lab = NetnsLab(("h1",), net=78)
    with pytest.raises(RuntimeError), lab:
        assert sorted(lab.leftovers()) == sorted([lab.hub, lab.ns("h1")])
        raise RuntimeError("a failure inside the lab")
    assert lab.leftovers() == []
