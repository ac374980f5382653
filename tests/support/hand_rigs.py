"""Rigs with a chosen actuator behind bytes packed by hand, each in its own process.

The bytes follow deploy/udp-protocol.md's tables and OpenFresco's ECGenericTCP (11 native
int32 sizes, then records of ``data_size`` native float64; ``setTrialResponse`` = 3,
``getDaqResponse`` = 6, ``DIE`` = 99), written here with :mod:`struct`, never through
``messages/``. Behind them the emulator's physics (:class:`~daemon.rig.emulator.RigPhysics`:
the actuator plant and the Dahl damper at the received current) with the actuator of the
test:

- ``"none"``: no lag, a servo that reaches each command within the step, so each reply
  carries the command before (x_m(k) = u_c(k−1), the emulator's convention, and a real-time
  target's that measures at its tick), v_m its mean velocity over the step;
- ``"echo"``: the position is the command just received (x_m(k) = u_c(k), v_m the difference
  of the commands), as a server that echoes its trial displacement;
- ``"nominal"``: the vRTHS benchmark plant Gp (about 25 ms);
- ``"lag50"``: a first-order lag of 50 ms.

:func:`start` runs one in a fresh process and returns it with its port once it listens.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import socket
import struct
from typing import Any

ACTUATORS: dict[str, dict[str, Any] | None] = {
    "none": None,
    "echo": None,
    "nominal": {"model": "benchmark"},
    "lag50": {"model": "transfer_function", "num": [1.0], "den": [0.05, 1.0]},
}
"""The actuators labs have: ``[controller.actuator]`` of the server's physics (None: no plant,
the position follows the commands)."""

CMD = struct.Struct("<8I2d")  # magic version kind session sequence step flags reserved u_c I
REP = struct.Struct("<8I4d")  # magic version kind session sequence step status reserved x v F I
MAGIC, VERSION = 0x53485452, 2
SAFE_STOP, FINAL, PROBE = 2, 8, 16
SET_TRIAL_RESPONSE, GET_DAQ_RESPONSE, DIE = 3, 6, 99


class _Plant:
    """x_m, v_m, F of the server for a command and a coil current."""

    def __init__(self, actuator: str, dt: float) -> None:
        from daemon.config.root import config_from_mapping
        from daemon.rig.emulator import RigPhysics

        spec = ACTUATORS[actuator]
        cfg = config_from_mapping({} if spec is None else {"controller": {"actuator": spec}})
        self.physics = RigPhysics(cfg)
        self.lag_free = spec is None
        self.echo = actuator == "echo"
        self.u_prev = 0.0
        self.dt = float(cfg.simulation.dt)
        assert abs(self.dt - dt) < 1e-12, (self.dt, dt)
        self.x = self.v = self.force = self.current = 0.0

    def step(self, u: float, current: float) -> None:
        p = self.physics
        if self.lag_free:
            x = u if self.echo else self.u_prev
            self.u_prev = u
            self.v = (x - self.x) / self.dt
            self.x = x
            self.force = p.sim.force_at(self.x, self.v, current)
        else:
            p.step(u, current)
            self.x, self.v, self.force = p.x_m, p.v_m, p.force
        self.current = p.current


def recv_exactly(conn: socket.socket, n: int) -> bytes:
    """``n`` bytes from the stream ``conn``, however the peer split them; EOFError when it
    closes first."""
    buf = b""
    while len(buf) < n:
        part = conn.recv(n - len(buf))
        if not part:
            raise EOFError
        buf += part
    return buf


def _as_hardware() -> None:
    """A rig's own controller is not slowed by the host's other load: this process at
    SCHED_FIFO 60, above the loop's priorities, where the machine permits it. Called once the
    plant is built and its kernels loaded: a second of imports and compiling at that priority
    would hold a core from a real-time run beside it (off-clock tests run beside the real-time
    group; the suspected cause of such runs falling silent for 0.5-0.84 s, "numerical hung")."""
    import os

    with contextlib.suppress(AttributeError, OSError):
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(60))


def _serve_udp(actuator: str, dt: float, ready: Any, velocity: bool) -> None:
    plant = _Plant(actuator, dt)  # built (imports, kernels) before it outranks the loop
    _as_hardware()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    ready.put(sock.getsockname()[1])
    while True:
        data, addr = sock.recvfrom(2048)
        if data == b"stop":
            return
        magic, version, kind, session, seq, step, flags, _, u, current = CMD.unpack(data)
        assert (magic, version, kind) == (MAGIC, VERSION, 1)
        if flags & PROBE:
            pass
        elif flags & FINAL:
            plant.step(plant.x, 0.0)
            continue
        else:
            plant.step(u, 0.0 if flags & SAFE_STOP else current)
        v = plant.v if velocity else 0.0
        rep = REP.pack(MAGIC, VERSION, 2, session, seq, step, 0, 0, plant.x, v, plant.force,
                       plant.current)  # fmt: skip
        sock.sendto(rep, addr)


def _serve_generic_tcp(actuator: str, dt: float, ready: Any, velocity: bool) -> None:
    plant = _Plant(actuator, dt)  # built (imports, kernels) before it outranks the loop
    _as_hardware()
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    ready.put(srv.getsockname()[1])
    conn, _ = srv.accept()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    sizes = struct.unpack("=11i", recv_exactly(conn, 44))
    n = sizes[10]
    # ECGenericTCP::setup(): control vectors from element 1 (disp vel accel force time), the
    # daq vectors from element 0, each after the previous
    c_disp = 1
    c_force = c_disp + sum(sizes[0:3])
    d_disp, d_vel = 0, sizes[5]
    d_force = sum(sizes[5:8])
    d_time = d_force + sizes[8]
    rec_fmt = f"={n}d"
    trial = False
    while True:
        try:
            rec = struct.unpack(rec_fmt, recv_exactly(conn, 8 * n))
        except EOFError:
            return
        if rec[0] == DIE:
            return
        if rec[0] == SET_TRIAL_RESPONSE:
            trial = True
            continue
        if rec[0] != GET_DAQ_RESPONSE:
            continue
        u = rec[c_disp]
        current = rec[c_force] if sizes[3] else 0.0
        if trial:  # the link check's requests come with no trial: they move nothing
            plant.step(u, current)
        trial = False
        out = [0.0] * n
        out[d_disp] = plant.x
        if sizes[6] and velocity:
            out[d_vel] = plant.v
        if sizes[8]:
            out[d_force] = plant.force
        if sizes[9]:
            out[d_time] = rec[c_force + sizes[3]] if sizes[4] else 0.0
        conn.sendall(struct.pack(rec_fmt, *out))


def start(
    protocol: str, actuator: str, dt: float = 0.002, velocity: bool = True
) -> tuple[mp.process.BaseProcess, int]:
    """A hand-packed rig (``"udp"`` or ``"openfresco"``, GenericTCP over TCP) with
    ``actuator`` (:data:`ACTUATORS`) in a fresh process, and its port once it listens.
    ``velocity=False``: the velocity channel is sent as a constant 0."""
    ctx = mp.get_context("spawn")
    ready = ctx.Queue()
    target = _serve_udp if protocol == "udp" else _serve_generic_tcp
    proc = ctx.Process(target=target, args=(actuator, dt, ready, velocity), daemon=True)
    proc.start()
    import queue

    for _ in range(120):
        try:
            return proc, int(ready.get(timeout=0.5))
        except queue.Empty:
            if not proc.is_alive():
                break
    raise RuntimeError(f"the hand-packed {protocol} rig did not come up (exit {proc.exitcode})")


def stop(proc: mp.process.BaseProcess, protocol: str, port: int) -> None:
    """End a rig of :func:`start` (a GenericTCP one ends with its connection)."""
    if protocol == "udp" and proc.is_alive():
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.sendto(b"stop", ("127.0.0.1", port))
        s.close()
    proc.join(5.0)
    if proc.is_alive():
        proc.terminate()
        proc.join(5.0)
