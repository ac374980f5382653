"""The rig emulator as hardware must behave: watchdog hold with zero current, re-arm only on a new
session, FINAL, catching up lost steps, GenericTCP actions, added latency."""

from __future__ import annotations

import socket
import struct
import time
from typing import Any

import numpy as np
import pytest

from daemon.config.root import RthsConfig
from daemon.lifecycle import ReturnType
from daemon.rig.emulator import RigEmulator, RigPhysics
from daemon.rig.interface import RigCommand
from daemon.rig.openfresco import OpenFrescoBridge
from daemon.rig.udp import UdpBridge
from messages.codes import Reason
from messages.openfresco import CTRL_SIZES, DAQ_SIZES, Action, encode_sizes
from messages.rig_udp import CommandFlags, ReplyStatus, UdpReply, decode_reply, encode_command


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
    emu = RigEmulator(RthsConfig(), "udp", watchdog_s=0.03)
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
    emu = RigEmulator(RthsConfig(), "udp", watchdog_s=0.02)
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
    emu = RigEmulator(cfg, "udp", watchdog_s=5.0)
    ref = RigPhysics(cfg)
    with emu:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(1.0)
        s.connect(emu.address)
        seq = 0

        def send(step: int, u: float, i: float, flags: int = CommandFlags.ENABLE) -> UdpReply:
            nonlocal seq
            seq += 1
            s.send(encode_command(7, seq, step, 0, u, i, flags))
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
    emu = RigEmulator(RthsConfig(), "udp", watchdog_s=5.0)
    with emu:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(1.0)
        s.connect(emu.address)
        s.send(encode_command(9, 1, 0, 0, 1e-3, 0.5, CommandFlags.ENABLE))  # no RESET
        r = decode_reply(s.recv(256))
        assert isinstance(r, UdpReply) and r.status & ReplyStatus.TRIPPED
        s.send(encode_command(9, 2, 0, 0, 1e-3, 0.5, CommandFlags.ENABLE | CommandFlags.RESET))
        r = decode_reply(s.recv(256))
        assert isinstance(r, UdpReply) and r.status == ReplyStatus.OK
        s.send(encode_command(9, 3, 1, 0, 1e-3, 9.0, CommandFlags.ENABLE))  # 9 A > I_max
        r = decode_reply(s.recv(256))
        assert isinstance(r, UdpReply) and r.status & ReplyStatus.CMD_REJECTED
        s.send(b"garbage")
        s.close()
        assert _wait(lambda: emu.stats.rejected == 1)


def test_added_latency_shows_in_the_round_trip(bridge_config: Any) -> None:
    emu = RigEmulator(RthsConfig(), "udp", latency_s=3e-3, jitter_s=1e-3, seed=3, watchdog_s=5.0)
    with emu:
        b = _udp_bridge(bridge_config, emu.address[1])
        _drive(b, 30)
        rtt = b.stats.rtt_sum_ns / b.stats.replies / 1e6
        assert 3.0 <= rtt <= 20.0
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
    # a bare server records what the client sends: sizes, trial + daq records, DIE
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    cfg = bridge_config(
        "openfresco",
        srv.getsockname()[1],
        rig={
            "openfresco": {"port": srv.getsockname()[1], "data_size": 16, "reply_timeout_ms": 20.0}
        },
    )
    b = OpenFrescoBridge(cfg)
    assert b.configure() is ReturnType.OK
    conn, _ = srv.accept()
    conn.settimeout(2.0)
    head = conn.recv(44)
    assert struct.unpack("=11i", head) == (*CTRL_SIZES, *DAQ_SIZES, 16)
    assert b.activate() is ReturnType.OK
    cmd = RigCommand(step=3, u_c=1.5e-3, v_body=0.0)
    b.write(cmd)
    trial = _recv_record(conn, 16)
    ask = _recv_record(conn, 16)
    assert trial[0] == Action.SET_TRIAL_RESPONSE and trial[1] == 1.5e-3
    assert trial[2] == 0.0 and trial[3] == pytest.approx(3 * 0.002)
    assert ask[0] == Action.GET_DAQ_RESPONSE
    # an answer for an earlier step is discarded; then the right one is taken
    conn.sendall(_record(16, 9.0, 0.0, 0.0, 2 * 0.002) + _record(16, 1.4e-3, 0.01, 55.0, 0.006))
    assert b.read() is ReturnType.OK
    assert (b.state.x_m, b.state.v_m, b.state.force) == (1.4e-3, 0.01, 55.0)
    assert b.stats.rejected == {"LATE": 1}
    b.deactivate()
    hold = _recv_record(conn, 16)
    assert hold[0] == Action.SET_TRIAL_RESPONSE and hold[2] == 0.0
    b.cleanup()
    die = _recv_record(conn, 16)
    assert die[0] == Action.DIE
    conn.close()
    srv.close()


def test_openfresco_connection_lost_trips_at_once(bridge_config: Any) -> None:
    emu = RigEmulator(RthsConfig(), "openfresco", watchdog_s=5.0)
    with emu:
        b = OpenFrescoBridge(bridge_config("openfresco", emu.address[1]))
        assert b.configure() is ReturnType.OK and b.activate() is ReturnType.OK
        assert _drive(b, 20) == [ReturnType.OK] * 20
        emu._drop_client()  # the server goes away
        rv = _drive(b, 3, k0=20)
        assert ReturnType.DEACTIVATE in rv
        ev = b.drain_events()
        assert ev[0].reason is Reason.HARDWARE_ERROR and "connection" in ev[0].message
        b.shutdown()


def test_openfresco_server_missing_fails_configure(bridge_config: Any) -> None:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    b = OpenFrescoBridge(bridge_config("openfresco", port))
    assert b.configure() is ReturnType.ERROR and str(port) in b.error_message
