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


def test_rig_examples_aim_at_the_emulators_defaults_with_lab_limits() -> None:
    from daemon.loop.chain import run_chain
    from daemon.rig.emulator import DEFAULT_PORTS

    for name, backend in (("rig-udp.toml", "udp"), ("rig-openfresco.toml", "openfresco")):
        cfg = load_config(DEPLOY / name)
        rig = cfg.rig
        assert rig.backend == backend and rig.law_timing == "causal"
        own = getattr(rig, backend)
        assert own.host == "127.0.0.1" and own.port == DEFAULT_PORTS[backend]
        assert own.reply_timeout_ms < cfg.deadline * 1e3  # a reply within the step
        lim = rig.interlock
        assert lim.watchdog_steps * cfg.step_dt <= 0.05  # a dead rig stops the test in 50 ms
        assert cfg.loop.abort_consecutive <= 25 and cfg.loop.hang_limit <= 25
        assert cfg.loop.duration_s >= 16.0  # the whole crossing
        if backend == "openfresco":
            assert own.transport == "tcp" and not own.check_time
            assert own.channel_map().describe() == (
                "control u_c=disp current=force time=time; "
                "daq x_m=disp v_m=vel force=force current=none time=time"
            )
    # the limits leave the default crossing room: it runs through the virtual rig untripped
    cfg = load_config(DEPLOY / "rig-udp.toml")
    virtual = cfg.model_copy(update={"rig": cfg.rig.model_copy(update={"backend": "virtual"})})
    res = run_chain(virtual, 8000)
    assert res.outcome == "completed", res.events
    lim = cfg.rig.interlock
    assert abs(res.u_c).max() < 0.5 * lim.stroke_max_m
    assert abs(res.f_ss).max() < 0.5 * lim.force_max_n
