"""The rig emulator as hardware must behave: watchdog armed by the first command and holding
with zero current, re-armed only by a new session, FINAL, probes that change nothing, catching
up lost steps, GenericTCP actions and layouts, a client that pauses after its sizes, added
latency."""

from __future__ import annotations

import select
import socket
import struct
import threading
import time
from typing import Any

import numpy as np
import pytest

from daemon.config.root import RthsConfig
from daemon.lifecycle import ReturnType
from daemon.rig.emulator import RigEmulator, RigPhysics
from daemon.rig.interface import RTT_PROBES, RigCommand
from daemon.rig.openfresco import OpenFrescoBridge
from daemon.rig.udp import UdpBridge
from messages.codes import Reason
from messages.openfresco import CTRL_SIZES, DAQ_SIZES, Action, encode_sizes
from messages.rig_udp import (
    CommandFlags,
    ReplyDetail,
    ReplyStatus,
    UdpReply,
    decode_reply,
    encode_command,
    split_detail,
)
from tests.daemon.rig.conftest import make_emulator


def _wait(cond: Any, timeout: float = 2.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.002)
    return cond()


def _udp_bridge(bridge_config: Any, port: int, **kw: Any) -> UdpBridge:
    b = UdpBridge(bridge_config("udp", port, **kw))
    assert b.configure() is ReturnType.OK and b.activate() is ReturnType.OK
    return b


def _drive(b: Any, n: int, k0: int = 0, amp: float = 2e-3, v: float = 0.2) -> list[ReturnType]:
    cmd = RigCommand()
    out = []
    for k in range(k0, k0 + n):
        cmd.step = k
        cmd.u_c = amp * np.sin(2 * np.pi * 2.0 * k * 0.002)
        cmd.v_body, cmd.v_bogie = v, 0.0  # skyhook active: current flows
        out.append(b.exchange(cmd))
    return out


def test_watchdog_holds_position_and_zeroes_current(bridge_config: Any) -> None:
    emu = RigEmulator(RthsConfig(), "udp", port=0, watchdog_s=0.03)
    with emu:
        law = {"law": {"kind": "constant_current", "current": 1.0}}
        b = _udp_bridge(bridge_config, emu.address[1], rig=law)
        assert _drive(b, 200) == [ReturnType.OK] * 200
        assert emu.physics.current > 0.9 and not emu.tripped
        t_last = time.monotonic()
        assert _wait(lambda: emu.tripped)
        assert time.monotonic() - t_last >= 0.03
        held = emu.physics.x_m
        # it keeps holding in real time until at rest: the coil current decays to zero
        assert _wait(lambda: emu.physics.at_rest, 3.0)
        assert emu.physics.current < 1e-6
        assert abs(emu.physics.x_m - held) < 0.05 * abs(held) + 1e-5
        # a later command of the same session is not followed, and the bridge trips on it
        assert _drive(b, 1, k0=200) == [ReturnType.DEACTIVATE]
        ev = b.drain_events()
        assert ev[-1].reason is Reason.HARDWARE_ERROR and "watchdog" in ev[-1].message
        assert b.state.status & ReplyStatus.TRIPPED
        # a new session re-arms it
        b.deactivate()
        assert b.activate() is ReturnType.OK
        assert _drive(b, 5) == [ReturnType.OK] * 5 and not emu.tripped
        assert emu.stats.sessions == 2 and emu.stats.trips == 1
        b.shutdown()


def test_final_command_leaves_the_rig_safe_without_a_trip(bridge_config: Any) -> None:
    emu = RigEmulator(RthsConfig(), "udp", port=0, watchdog_s=0.02)
    with emu:
        b = _udp_bridge(bridge_config, emu.address[1])
        _drive(b, 50)
        b.deactivate()
        assert _wait(lambda: emu.safe_state)
        time.sleep(0.06)
        assert not emu.tripped and emu.stats.trips == 0
        assert _wait(lambda: emu.physics.current < 1e-6, 3.0)
        b.cleanup()


def test_a_gap_in_steps_is_filled_by_holding_the_last_command() -> None:
    cfg = RthsConfig()
    emu = RigEmulator(cfg, "udp", port=0, watchdog_s=5.0)
    ref = RigPhysics(cfg)
    with emu:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(1.0)
        s.connect(emu.address)
        seq = 0

        def send(step: int, u: float, i: float, flags: int = CommandFlags.ENABLE) -> UdpReply:
            nonlocal seq
            seq += 1
            s.send(encode_command(7, seq, step, u, i, flags))
            r = decode_reply(s.recv(256))
            assert isinstance(r, UdpReply)
            return r

        send(0, 1e-3, 0.5, CommandFlags.ENABLE | CommandFlags.RESET)
        send(1, 2e-3, 0.5)
        r = send(4, 3e-3, 1.0)  # steps 2 and 3 lost
        s.close()
    for u, i in ((1e-3, 0.5), (2e-3, 0.5), (2e-3, 0.5), (2e-3, 0.5), (3e-3, 1.0)):
        ref.step(u, i)
    assert r.x_m == ref.x_m and r.force == ref.force and r.step == 4
    assert emu.stats.applied_steps == 5


def test_unarmed_commands_and_out_of_range_current() -> None:
    emu = RigEmulator(RthsConfig(), "udp", port=0, watchdog_s=5.0)
    with emu:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(1.0)
        s.connect(emu.address)
        s.send(encode_command(9, 1, 0, 1e-3, 0.5, CommandFlags.ENABLE))  # no RESET
        r = decode_reply(s.recv(256))
        assert isinstance(r, UdpReply) and r.status & ReplyStatus.TRIPPED
        assert split_detail(r.detail) == (ReplyDetail.NOT_ARMED, 0)
        s.send(encode_command(9, 2, 0, 1e-3, 0.5, CommandFlags.ENABLE | CommandFlags.RESET))
        r = decode_reply(s.recv(256))
        assert isinstance(r, UdpReply) and r.status == ReplyStatus.OK and r.detail == 0
        s.send(encode_command(9, 3, 1, 1e-3, 9.0, CommandFlags.ENABLE))  # 9 A > I_max
        r = decode_reply(s.recv(256))
        assert isinstance(r, UdpReply) and r.status & ReplyStatus.CMD_REJECTED
        assert split_detail(r.detail) == (ReplyDetail.COMMAND_REFUSED, 9000)  # mA
        s.send(b"garbage")
        s.close()
        assert _wait(lambda: emu.stats.rejected == 1)


def test_added_latency_shows_in_the_round_trip(bridge_config: Any) -> None:
    emu = RigEmulator(
        RthsConfig(), "udp", port=0, latency_s=3e-3, jitter_s=1e-3, seed=3, watchdog_s=5.0
    )
    # a 50 ms deadline, which the 3-4 ms round trip fits in with room for a loaded machine's
    # delays of the emulator's thread (the link check refuses a rig slower than the deadline;
    # at 10 ms, beside two busy processes, it once did)
    with emu:
        b = _udp_bridge(bridge_config, emu.address[1], loop={"rate_hz": 20.0})
        assert b.probe_rtt_s is not None and b.probe_rtt_s >= 3e-3
        _drive(b, 30)
        rtt = b.stats.rtt_sum_ns / b.stats.replies / 1e6
        assert rtt >= 3.0  # the emulator's 3 ms at least; how much more is the machine's
        b.shutdown()


def test_a_rig_slower_than_the_deadline_fails_the_link_check_with_its_round_trip(
    bridge_config: Any,
) -> None:
    from daemon.rig.registry import RigUnreachableError, check_link

    emu = RigEmulator(RthsConfig(), "udp", port=0, latency_s=0.8, watchdog_s=5.0)
    with emu:
        cfg = bridge_config("udp", emu.address[1], rig={"udp": {"probe_timeout_s": 3.0}})
        b = UdpBridge(cfg)
        assert b.configure() is ReturnType.ERROR
        assert b.probe_rtt_s is not None and 0.8 <= b.probe_rtt_s < 3.0
        msg = b.error_message
        assert f"round trip {b.probe_rtt_s * 1e3:.1f} ms at the link check" in msg
        assert "longer than the loop's deadline of 2 ms" in msg and f":{emu.address[1]}" in msg
        assert b.lifecycle.name == "UNCONFIGURED" and b.sock is None
        with pytest.raises(RigUnreachableError, match="round trip") as exc:
            check_link(cfg)
        assert exc.value.exit_code == 3


@pytest.mark.parametrize("variant", ["openfresco", "openfresco-udp"])
def test_an_openfresco_server_slower_than_the_deadline_fails_the_link_check_with_its_round_trip(
    variant: str, bridge_config: Any
) -> None:
    from daemon.rig.registry import RigUnreachableError, check_link

    emu = make_emulator(variant, latency_s=0.1, watchdog_s=5.0)
    with emu:
        cfg = bridge_config(variant, emu.address[1])
        b = OpenFrescoBridge(cfg)
        assert b.configure() is ReturnType.ERROR
        assert b.probe_rtt_s is not None and 0.1 <= b.probe_rtt_s < 5.0
        msg = b.error_message
        assert f"round trip {b.probe_rtt_s * 1e3:.1f} ms at the link check" in msg
        assert "longer than the loop's deadline of 2 ms" in msg and f":{emu.address[1]}" in msg
        assert b.lifecycle.name == "UNCONFIGURED" and b.sock is None
        assert emu.stats.commands == 0  # the link check moved nothing
        assert _wait(lambda: emu.client is None)  # it serves one client at a time
        with pytest.raises(RigUnreachableError, match="round trip") as exc:
            check_link(cfg)
        assert exc.value.exit_code == 3


@pytest.mark.parametrize("variant", ["openfresco", "openfresco-udp"])
def test_an_openfresco_server_within_the_deadline_passes_the_link_check_and_serves(
    variant: str, bridge_config: Any
) -> None:
    emu = make_emulator(variant, latency_s=3e-3, watchdog_s=5.0)
    with emu:  # a 50 ms deadline the 3 ms round trip fits in
        b = OpenFrescoBridge(bridge_config(variant, emu.address[1], loop={"rate_hz": 20.0}))
        assert b.configure() is ReturnType.OK, b.error_message
        assert b.probe_rtt_s is not None and 3e-3 <= b.probe_rtt_s <= 0.05
        assert b.activate() is ReturnType.OK
        assert _drive(b, 20) == [ReturnType.OK] * 20
        assert b.stats.replies == 20 and not b.stats.rejected  # no probe answer taken for a step
        b.shutdown()


def _raw_tcp(port: int, ctrl: tuple[int, ...], daq: tuple[int, ...], n: int) -> socket.socket:
    c = socket.create_connection(("127.0.0.1", port), timeout=2.0)
    c.sendall(encode_sizes(ctrl, daq, n))
    return c


def _record(n: int, *vals: float) -> bytes:
    r = np.zeros(n)
    r[: len(vals)] = vals
    return r.tobytes()


def _recv_record(c: socket.socket, n: int) -> np.ndarray:
    buf = b""
    while len(buf) < 8 * n:
        part = c.recv(8 * n - len(buf))
        assert part
        buf += part
    return np.frombuffer(buf, dtype=np.float64)


@pytest.mark.parametrize("emulator", ["openfresco"], indirect=True)
def test_generic_tcp_actions(emulator: RigEmulator) -> None:
    n = 32
    c = _raw_tcp(emulator.address[1], CTRL_SIZES, DAQ_SIZES, n)
    ref = RigPhysics(RthsConfig())
    for k in range(10):
        u, i = 1e-3 * k, 0.8
        c.sendall(_record(n, Action.SET_TRIAL_RESPONSE, u, i, k * 0.002))
        ref.step(u, i)
    c.sendall(_record(n, Action.GET_DAQ_RESPONSE))
    daq = _recv_record(c, n)
    assert (daq[0], daq[1], daq[2], daq[3]) == (ref.x_m, ref.v_m, ref.force, 9 * 0.002)
    c.sendall(_record(n, Action.GET_FORCE))
    assert _recv_record(c, n)[0] == ref.force
    c.sendall(_record(n, Action.GET_TANGENT_STIFF))
    kt = _recv_record(c, n)[0]
    assert kt == pytest.approx(ref.tangent_stiffness()) and kt > 0
    c.sendall(_record(n, Action.DIE))
    assert c.recv(8) == b""  # the server closed the connection
    c.close()
    assert _wait(lambda: emulator.safe_state and emulator.client is None)


@pytest.mark.parametrize("emulator", ["openfresco"], indirect=True)
def test_generic_tcp_bad_sizes_are_refused(emulator: RigEmulator) -> None:
    c = socket.create_connection(emulator.address, timeout=2.0)
    c.sendall(struct.pack("=11i", 300, 0, 0, 0, 0, 1, 0, 0, 0, 0, 256))
    assert c.recv(8) == b""
    c.close()
    assert _wait(lambda: emulator.stats.rejected == 1)


def test_openfresco_bridge_sends_the_ecgenerictcp_stream(bridge_config: Any) -> None:
    # a bare server records what the client sends: sizes, the getDaq probes of the link check,
    # trial + daq records (the same buffer, as ECGenericTCP's), the hold, DIE
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    cfg = bridge_config(
        "openfresco", port, rig={"openfresco": {"data_size": 16, "reply_timeout_ms": 20.0}}
    )
    b = OpenFrescoBridge(cfg)
    conn: list[socket.socket] = []
    probes: list[np.ndarray] = []
    configured = threading.Event()

    def serve_probes() -> None:
        c, _ = srv.accept()
        c.settimeout(2.0)
        conn.append(c)
        assert struct.unpack("=11i", c.recv(44)) == (*CTRL_SIZES, *DAQ_SIZES, 16)
        while not configured.is_set():  # each probe answered, until configure is over
            r, _, _ = select.select((c,), (), (), 0.05)
            if r:
                probes.append(_recv_record(c, 16))
                c.sendall(_record(16, 0.0, 0.0, 12.0 + len(probes) - 1, 0.0))

    t = threading.Thread(target=serve_probes)
    t.start()
    ok = b.configure()
    configured.set()
    t.join()
    assert ok is ReturnType.OK, b.error_message
    (c,) = conn
    assert 1 <= len(probes) <= RTT_PROBES
    assert all(p[0] == Action.GET_DAQ_RESPONSE and not p[1:].any() for p in probes)
    assert b.probe_rtt_s is not None
    assert b.probe_answer is not None and b.probe_answer[2] == 12.0
    assert b.activate() is ReturnType.OK
    b.write(RigCommand(step=3, u_c=1.5e-3, v_body=0.0))
    trial = _recv_record(c, 16)
    ask = _recv_record(c, 16)
    assert trial[0] == Action.SET_TRIAL_RESPONSE and trial[1] == 1.5e-3
    assert trial[2] == 0.0 and trial[3] == pytest.approx(3 * 0.002)
    assert ask[0] == Action.GET_DAQ_RESPONSE and (ask[1:] == trial[1:]).all()
    # the answer comes after the timeout: the step holds; the next step discards it by order
    assert b.read() is ReturnType.OK and not b.state.fresh
    c.sendall(_record(16, 9.0, 0.0, 0.0, 0.0))
    b.write(RigCommand(step=4, u_c=1.6e-3))
    _recv_record(c, 16), _recv_record(c, 16)
    c.sendall(_record(16, 1.4e-3, 0.01, 55.0, 0.0))  # daq time 0: no echo needed
    assert b.read() is ReturnType.OK and b.state.fresh
    assert (b.state.x_m, b.state.v_m, b.state.force) == (1.4e-3, 0.01, 55.0)
    assert b.stats.rejected == {"LATE": 1}
    b.deactivate()
    hold = _recv_record(c, 16)
    assert hold[0] == Action.SET_TRIAL_RESPONSE and hold[2] == 0.0
    b.cleanup()
    die = _recv_record(c, 16)
    assert die[0] == Action.DIE
    c.close()
    srv.close()


def test_openfresco_connection_lost_trips_at_once(bridge_config: Any) -> None:
    emu = RigEmulator(RthsConfig(), "openfresco", port=0, watchdog_s=5.0)
    with emu:
        b = OpenFrescoBridge(bridge_config("openfresco", emu.address[1]))
        assert b.configure() is ReturnType.OK and b.activate() is ReturnType.OK
        assert _drive(b, 20) == [ReturnType.OK] * 20
        emu._drop_client()  # the server goes away
        rv = _drive(b, 3, k0=20)
        assert ReturnType.DEACTIVATE in rv
        ev = b.drain_events()
        # closed, or reset when the server still had unread requests
        assert ev[0].reason is Reason.RIG_LINK_LOST
        msg = ev[0].message
        assert "the server closed the connection" in msg or "the server reset the connection" in msg
        assert f":{emu.address[1]}" in ev[0].message
        b.shutdown()


def test_openfresco_server_missing_fails_configure(bridge_config: Any) -> None:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    b = OpenFrescoBridge(bridge_config("openfresco", port))
    t0 = time.monotonic()
    assert b.configure() is ReturnType.ERROR and f"127.0.0.1:{port}" in b.error_message
    assert "Connection refused" in b.error_message
    assert time.monotonic() - t0 < 5.0  # refused: connect_timeout_s (5 s) not waited out


def test_default_ports_are_the_backends_defaults() -> None:
    from daemon.rig.emulator import DEFAULT_PORTS
    from daemon.rig.settings import OpenFrescoSettings, UdpSettings

    assert {"udp": UdpSettings().port, "openfresco": OpenFrescoSettings().port} == DEFAULT_PORTS
    assert RigEmulator(RthsConfig(), "openfresco")._port == OpenFrescoSettings().port


def test_generic_tcp_watchdog_arms_at_the_first_command_not_at_connect() -> None:
    emu = RigEmulator(RthsConfig(), "openfresco", port=0, watchdog_s=0.03)
    with emu:
        n = 32
        c = socket.create_connection(emu.address, timeout=2.0)
        head = encode_sizes(CTRL_SIZES, DAQ_SIZES, n)
        c.sendall(head[:20])  # a client that pauses inside its sizes …
        time.sleep(0.08)
        c.sendall(head[20:])
        time.sleep(0.12)  # … and after them (OpenFresco waits for the operator here)
        c.sendall(_record(n, Action.GET_DAQ_RESPONSE))  # a probe is not a command
        assert _recv_record(c, n)[0] == 0.0
        time.sleep(0.08)
        assert not emu.tripped and not emu.armed and emu.client is not None
        c.sendall(_record(n, Action.SET_TRIAL_RESPONSE, 1e-3, 0.5, 0.0))
        assert _wait(lambda: emu.armed)
        assert _wait(lambda: emu.tripped, 1.0)  # then silence trips it: connection closed
        assert c.recv(8) == b""
        c.close()


def test_generic_tcp_refuses_a_client_whose_sizes_differ_from_its_layout() -> None:
    from daemon.config.root import config_from_mapping

    # a server measuring disp and force only (no velocity), current in disp[1]
    cfg = config_from_mapping(
        {
            "rig": {
                "openfresco": {
                    "control": {"current": "disp[1]", "time": "none"},
                    "daq": {"v_m": "none", "time": "none"},
                }
            }
        }
    )
    emu = RigEmulator(cfg, "openfresco", port=0, daq_vectors=("disp", "force"), watchdog_s=5.0)
    with emu:
        c = _raw_tcp(emu.address[1], CTRL_SIZES, DAQ_SIZES, 16)  # the default layout
        assert c.recv(8) == b""
        c.close()
        assert _wait(lambda: emu.stats.rejected == 1)
        assert "layout" in emu.stats.last_reason
        c = _raw_tcp(emu.address[1], (2, 0, 0, 0, 0), (1, 0, 0, 1, 0), 16)
        c.sendall(_record(16, Action.SET_TRIAL_RESPONSE, 1e-3, 0.7))
        c.sendall(_record(16, Action.GET_DAQ_RESPONSE))
        daq = _recv_record(c, 16)
        assert daq[0] == emu.physics.x_m and daq[1] == emu.physics.force
        assert emu.physics.current_cmd == 0.7  # the current came from disp[1]
        c.close()


def test_probe_answers_the_present_state_and_changes_nothing() -> None:
    emu = RigEmulator(RthsConfig(), "udp", port=0, watchdog_s=0.03)
    with emu:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(1.0)
        s.connect(emu.address)
        for seq in range(1, 4):
            s.send(encode_command(0, seq, 0, 5e-3, 1.0, CommandFlags.PROBE))
            r = decode_reply(s.recv(256))
            assert isinstance(r, UdpReply) and r.sequence == seq and r.session == 0
            assert r.status & ReplyStatus.SAFE_STATE and r.x_m == 0.0
        time.sleep(0.06)
        assert emu.stats.probes == 3 and emu.stats.commands == 0
        assert emu.stats.applied_steps == 0 and not emu.armed and not emu.tripped
        s.close()


def test_generic_tcp_over_udp_hello_sizes_records_and_its_own_clock() -> None:
    emu = RigEmulator(
        RthsConfig(), "openfresco", port=0, openfresco_transport="udp", daq_time="clock"
    )
    with emu:
        n = 16
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(1.0)
        s.connect(emu.address)
        s.send(b"a")
        assert s.recv(16) == b"b"
        s.send(encode_sizes(CTRL_SIZES, DAQ_SIZES, n))
        time.sleep(0.05)
        s.send(_record(n, Action.SET_TRIAL_RESPONSE, 1e-3, 0.5, 123.0))
        s.send(_record(n, Action.GET_DAQ_RESPONSE))
        daq = np.frombuffer(s.recv(65536), dtype=np.float64)
        assert daq.size == n and daq[0] == emu.physics.x_m
        assert 0.04 < daq[3] < 1.0  # its own clock since the hello, not the 123 s it was sent
        s.send(_record(n, Action.DIE))
        assert _wait(lambda: emu.peer is None and emu.safe_state)
        s.close()
