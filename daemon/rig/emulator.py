"""``rths rig-emulator``: a stand-alone process that plays the hardware behind a real socket.

The actuator plant (``[controller.actuator]``, ZOH at ``simulation.dt``, with its exact piston
velocity) and the modified Dahl damper (``[damper]``) driven by the received coil current — the
:class:`~substructures.rig.simulated.SimulatedRig` of the ``virtual`` backend, with the current
as an input instead of a law — behind the
rths UDP protocol or an OpenFresco GenericTCP server. Commands step the physics: one step per
step index (a gap in the indices, from lost commands, is filled by holding the last command, so
emulated time follows the bridge's). Replies can be delayed (``latency + U(0, jitter)``) and
dropped (probability ``loss``, drawn from ``seed``).

Safety as a rig must have it:

- watchdog: no command for ``watchdog_s`` while a session is armed → the rig holds its position
  (the actuator is commanded to where it is) and the coil current goes to zero; it keeps doing
  so, stepping in real time until at rest. UDP: every later reply has TRIPPED and commands are
  ignored until one carries RESET. GenericTCP, which has no status word, closes the connection;
- a command with SAFE_STOP or FINAL runs with zero current whatever it asks; after FINAL the rig
  holds (SAFE_STATE) and its watchdog is off; a client that disconnects leaves it the same way;
- a command out of the rig's own range (a current outside [0, I_max]) is refused (CMD_REJECTED)
  and the rig holds.

Each session (a UDP command with RESET, a new GenericTCP connection) is a new test on a rig at
rest in neutral: the emulator restarts its physics then (real hardware would be in neutral after
the previous test's safe stop).
"""

from __future__ import annotations

import contextlib
import heapq
import logging
import math
import random
import select
import socket
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np

from messages.openfresco import (
    SIZES_COUNT,
    Action,
    DaqLayout,
    SizesRejection,
    decode_sizes,
)
from messages.rig_udp import (
    CommandFlags,
    ReplyStatus,
    UdpRejection,
    decode_command,
    encode_reply,
)
from substructures.rig.simulated import SimulatedRig

if TYPE_CHECKING:
    from daemon.config.root import RthsConfig

__all__ = ["EmulatorStats", "RigEmulator", "RigPhysics"]

log = logging.getLogger("rths.rig_emulator")

Protocol = Literal["udp", "openfresco"]
_MAX_CATCH_UP = 1000
"""Most steps one command may advance the physics by (a larger gap is a new start)."""


class RigPhysics:
    """The emulated rig's physics: a :class:`SimulatedRig` driven by the received current.

    One step per loop step; the last step's values are kept for the replies.

    Parameters
    ----------
    cfg
        ``controller.actuator``, ``damper`` and ``simulation.dt``.
    """

    def __init__(self, cfg: RthsConfig) -> None:
        self.dt = float(cfg.simulation.dt)
        self.sim = SimulatedRig(cfg.controller.actuator, cfg.damper, self.dt)
        self.damper = self.sim.damper
        self.current_max = float(cfg.damper.current_max)
        self.reset()

    def reset(self) -> None:
        """At rest in neutral, no current."""
        self.sim.reset()
        self.x_m = 0.0
        self.v_m = 0.0
        self.force = float(self.damper.force_value)
        self.u = 0.0
        self.current_cmd = 0.0

    @property
    def current(self) -> float:
        """Coil current in effect (A)."""
        return float(self.damper.current)

    def step(self, u: float, current: float) -> None:
        """One step with command ``u`` (m) and coil current command ``current`` (A) held."""
        self.u = u
        self.current_cmd = current
        self.x_m, self.v_m = self.sim.move(u)
        self.force = self.sim.force_at(self.x_m, self.v_m, current)

    def tangent_stiffness(self) -> float:
        """dF/dx of the Dahl model in its present state (N/m)."""
        p = self.damper.params
        z = float(self.damper.z)
        s = (self.v_m > 0.0) - (self.v_m < 0.0)
        return p.k0 + (p.fda + p.fdb * self.current) * p.sigma * (1.0 - s * z)

    @property
    def at_rest(self) -> bool:
        """Velocity and current both negligible."""
        return abs(self.v_m) < 1e-7 and self.current < 1e-7


@dataclass
class EmulatorStats:
    """Counters of an emulator (since start)."""

    sessions: int = 0
    commands: int = 0
    applied_steps: int = 0
    replies: int = 0
    rejected: int = 0
    lost_in: int = 0
    lost_out: int = 0
    refused: int = 0
    trips: int = 0
    last_reason: str = ""
    by_action: dict[int, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, object]:
        return {
            "sessions": self.sessions,
            "commands": self.commands,
            "applied_steps": self.applied_steps,
            "replies": self.replies,
            "rejected": self.rejected,
            "lost_in": self.lost_in,
            "lost_out": self.lost_out,
            "refused": self.refused,
            "trips": self.trips,
        }


class RigEmulator:
    """The emulated rig behind a socket.

    Parameters
    ----------
    cfg
        Plant, damper and step (``controller.actuator``, ``damper``, ``simulation.dt``).
    protocol
        ``"udp"`` (rths rig protocol) or ``"openfresco"`` (GenericTCP server).
    host, port
        Where to listen; port 0 picks a free one (see :attr:`address`).
    latency_s, jitter_s
        Added delay of every reply: ``latency_s + U(0, jitter_s)`` (s).
    loss
        Probability of dropping a datagram (UDP: each command and each reply independently;
        GenericTCP: each daq answer) (-).
    seed
        Seed of the jitter and loss draws.
    watchdog_s
        Hold and zero the current after this long without a command (s).
    """

    def __init__(
        self,
        cfg: RthsConfig,
        protocol: Protocol = "udp",
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        latency_s: float = 0.0,
        jitter_s: float = 0.0,
        loss: float = 0.0,
        seed: int = 0,
        watchdog_s: float = 0.05,
    ) -> None:
        if protocol not in ("udp", "openfresco"):
            raise ValueError(f"protocol must be 'udp' or 'openfresco', got {protocol!r}")
        if not (latency_s >= 0 and jitter_s >= 0 and 0 <= loss < 1 and watchdog_s > 0):
            raise ValueError("latency, jitter ≥ 0, 0 ≤ loss < 1 and watchdog > 0 required")
        self.cfg = cfg
        self.protocol = protocol
        self.physics = RigPhysics(cfg)
        self.dt = self.physics.dt
        self.latency_s = float(latency_s)
        self.jitter_s = float(jitter_s)
        self.loss = float(loss)
        self.watchdog_s = float(watchdog_s)
        self._rng = random.Random(seed)
        self.stats = EmulatorStats()
        self._host, self._port = host, int(port)
        self.sock: socket.socket | None = None
        self.client: socket.socket | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._pending: list[tuple[float, int, bytes, object]] = []
        self._seq = 0
        # session state
        self.session: int | None = None
        self.armed = False
        self.tripped = False
        self.safe_state = True
        self.last_step: int | None = None
        self.last_cmd_t = 0.0
        self._idle_next = 0.0
        self._held_u = 0.0
        # GenericTCP client state
        self._layout: DaqLayout | None = None
        self._rbuf = bytearray()
        self._last_t = 0.0

    # -- set-up --------------------------------------------------------------------------------

    def open(self) -> tuple[str, int]:
        """Bind (and listen) on the configured address; returns the bound (host, port)."""
        if self.protocol == "udp":
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind((self._host, self._port))
        else:
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((self._host, self._port))
            sock.listen(1)
        sock.setblocking(False)
        self.sock = sock
        return self.address

    @property
    def address(self) -> tuple[str, int]:
        """The bound (host, port)."""
        if self.sock is None:
            raise RuntimeError("emulator not open")
        host, port = self.sock.getsockname()[:2]
        return str(host), int(port)

    def close(self) -> None:
        """Close every socket (the physics stays as it is)."""
        for s in (self.client, self.sock):
            if s is not None:
                with contextlib.suppress(OSError):
                    s.close()
        self.client = None
        self.sock = None

    def start_thread(self) -> tuple[str, int]:
        """Open and serve on a daemon thread (tests); :meth:`stop` ends it."""
        addr = self.open() if self.sock is None else self.address
        self._thread = threading.Thread(target=self.serve, name="rig-emulator", daemon=True)
        self._thread.start()
        return addr

    def request_stop(self) -> None:
        """Ask :meth:`serve` to return (safe from a signal handler or another thread)."""
        self._stop.set()

    def stop(self) -> None:
        """Ask :meth:`serve` to return, wait for the thread, close the sockets."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None
        self.close()

    def __enter__(self) -> RigEmulator:
        self.start_thread()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- the loop ------------------------------------------------------------------------------

    def serve(self, duration_s: float | None = None) -> None:
        """Serve until :meth:`stop` (or ``duration_s`` seconds)."""
        if self.sock is None:
            self.open()
        end = None if duration_s is None else time.monotonic() + duration_s
        while not self._stop.is_set():
            now = time.monotonic()
            if end is not None and now >= end:
                break
            self._flush_due(now)
            self._watchdog(now)
            timeout = 0.05
            if self._pending:
                timeout = min(timeout, max(0.0, self._pending[0][0] - now))
            if self.armed and not self.tripped:
                timeout = min(timeout, max(0.0, self.last_cmd_t + self.watchdog_s - now))
            if self._idling:
                timeout = min(timeout, max(0.0, self._idle_next - now))
            socks = [s for s in (self.sock, self.client) if s is not None]
            try:
                ready, _, _ = select.select(socks, (), (), timeout)
            except (OSError, ValueError):
                break
            for s in ready:
                if s is self.sock and self.protocol == "udp":
                    self._on_udp()
                elif s is self.sock:
                    self._on_accept()
                else:
                    self._on_tcp()
        self._flush_due(math.inf)

    @property
    def _idling(self) -> bool:
        return (self.tripped or self.safe_state) and not self.physics.at_rest

    def _watchdog(self, now: float) -> None:
        if self.armed and not self.tripped and now - self.last_cmd_t > self.watchdog_s:
            self._trip(f"no command for {(now - self.last_cmd_t) * 1e3:.1f} ms (watchdog)")
        if self._idling and now >= self._idle_next:
            # hold the position, zero current, in real time until at rest
            while self._idle_next <= now and not self.physics.at_rest:
                self.physics.step(self._held_u, 0.0)
                self._idle_next += self.dt
            if self.physics.at_rest:
                self._idle_next = now

    def _trip(self, why: str) -> None:
        self.tripped = True
        self.armed = False
        self.stats.trips += 1
        self.stats.last_reason = why
        self._hold()
        log.warning("rig emulator: %s: holding x = %.6g m, current 0", why, self._held_u)
        if self.protocol == "openfresco" and self.client is not None:
            self._drop_client()

    def _hold(self) -> None:
        self._held_u = self.physics.x_m
        self._idle_next = time.monotonic() + self.dt

    def _schedule(self, data: bytes, addr: object) -> None:
        if self.loss and self._rng.random() < self.loss:
            self.stats.lost_out += 1
            return
        delay = self.latency_s + (self._rng.random() * self.jitter_s if self.jitter_s else 0.0)
        if delay <= 0.0:
            self._send_now(data, addr)
            return
        self._seq += 1
        heapq.heappush(self._pending, (time.monotonic() + delay, self._seq, data, addr))

    def _flush_due(self, now: float) -> None:
        pend = self._pending
        while pend and pend[0][0] <= now:
            _, _, data, addr = heapq.heappop(pend)
            self._send_now(data, addr)

    def _send_now(self, data: bytes, addr: object) -> None:
        try:
            if self.protocol == "udp":
                if self.sock is not None:
                    self.sock.sendto(data, addr)  # type: ignore[arg-type]
            elif self.client is not None and addr is self.client:
                self.client.sendall(data)
            else:
                return
            self.stats.replies += 1
        except OSError:
            self.stats.refused += 1

    def _advance(self, step: int, u: float, current: float) -> None:
        """Step the physics to ``step``, filling a gap by holding the previous command."""
        ph = self.physics
        last = self.last_step
        n = 1 if last is None else step - last
        if n <= 0:
            return  # an old or repeated step: answer with the present state
        if n > _MAX_CATCH_UP:
            n = 1
        for _ in range(n - 1):
            ph.step(ph.u, ph.current_cmd)
        ph.step(u, current)
        self.last_step = step
        self.stats.applied_steps += n

    def _new_session(self) -> None:
        self.physics.reset()
        self.stats.sessions += 1
        self.tripped = False
        self.safe_state = False
        self.armed = True
        self.last_step = None
        self._held_u = 0.0
        self.last_cmd_t = time.monotonic()

    # -- UDP -----------------------------------------------------------------------------------

    def _on_udp(self) -> None:
        sock = self.sock
        assert sock is not None
        while True:
            try:
                data, addr = sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.stats.refused += 1
                return
            self._udp_datagram(data, addr)

    def _udp_datagram(self, data: bytes, addr: object) -> None:
        cmd = decode_command(data)
        if isinstance(cmd, UdpRejection):
            self.stats.rejected += 1
            self.stats.last_reason = str(cmd)
            return
        if self.loss and self._rng.random() < self.loss:
            self.stats.lost_in += 1
            return
        self.stats.commands += 1
        ph = self.physics
        status = ReplyStatus.OK
        if cmd.flags & CommandFlags.RESET:
            self.session = cmd.session
            self._new_session()
        if cmd.session != self.session or self.tripped:
            # not armed for this sender: hold, and say so
            status = ReplyStatus.TRIPPED | ReplyStatus.SAFE_STATE
        elif self.safe_state:
            status = ReplyStatus.SAFE_STATE
        else:
            self.last_cmd_t = time.monotonic()
            stop = bool(cmd.flags & (CommandFlags.SAFE_STOP | CommandFlags.FINAL))
            current = 0.0 if stop else cmd.current
            if not 0.0 <= current <= ph.current_max:
                status = ReplyStatus.CMD_REJECTED
                self._advance(cmd.step, ph.x_m, 0.0)
            else:
                self._advance(cmd.step, cmd.u_c, current)
            if cmd.flags & CommandFlags.FINAL:
                self.safe_state = True
                self.armed = False
                self._hold()
                return  # FINAL is not answered
            if stop:
                status |= ReplyStatus.SAFE_STATE
        reply = encode_reply(
            cmd.session,
            cmd.sequence,
            cmd.step,
            cmd.send_ns,
            ph.x_m,
            ph.v_m,
            ph.force,
            ph.current,
            status,
        )
        self._schedule(reply, addr)

    # -- GenericTCP ----------------------------------------------------------------------------

    def _on_accept(self) -> None:
        sock = self.sock
        assert sock is not None
        try:
            conn, peer = sock.accept()
        except (BlockingIOError, OSError):
            return
        if self.client is not None:  # one client at a time
            conn.close()
            return
        try:
            conn.settimeout(5.0)
            head = b""
            while len(head) < 4 * SIZES_COUNT:
                part = conn.recv(4 * SIZES_COUNT - len(head))
                if not part:
                    raise ConnectionError("closed before the sizes")
                head += part
        except OSError as exc:
            log.warning("rig emulator: GenericTCP client %s: %s", peer, exc)
            conn.close()
            return
        lay = decode_sizes(head)
        if isinstance(lay, SizesRejection):
            log.warning("rig emulator: GenericTCP client %s: bad sizes: %s", peer, lay.detail)
            self.stats.rejected += 1
            conn.close()
            return
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.setblocking(False)
        self.client = conn
        self._layout = lay
        self._rbuf.clear()
        self._new_session()
        log.info("rig emulator: GenericTCP client %s, sizes %s", peer, lay)

    def _drop_client(self) -> None:
        if self.client is not None:
            with contextlib.suppress(OSError):
                self.client.close()
        self.client = None
        self._layout = None
        self.armed = False
        if not self.tripped:
            self.safe_state = True
            self._hold()

    def _on_tcp(self) -> None:
        c = self.client
        if c is None:
            return
        try:
            data = c.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._drop_client()  # the client went away: hold with zero current
            return
        self._rbuf += data
        lay = self._layout
        assert lay is not None
        need = 8 * lay.data_size
        while len(self._rbuf) >= need and self.client is not None:
            rec = np.frombuffer(bytes(self._rbuf[:need]), dtype=np.float64)
            del self._rbuf[:need]
            self._tcp_record(rec, lay)

    def _tcp_record(self, rec: np.ndarray, lay: DaqLayout) -> None:
        a = rec[0]
        action = int(a) if math.isfinite(a) else -1
        self.stats.by_action[action] = self.stats.by_action.get(action, 0) + 1
        ph = self.physics
        cs, co = lay.ctrl_sizes, lay.ctrl_offsets
        if action == Action.SET_TRIAL_RESPONSE:
            self.stats.commands += 1
            if not self.armed:
                return
            self.last_cmd_t = time.monotonic()
            u = float(rec[co[0]]) if cs[0] else ph.u
            current = float(rec[co[3]]) if cs[3] else 0.0
            if cs[4]:
                t = float(rec[co[4]])
                step = round(t / self.dt) if math.isfinite(t) else (self.last_step or 0) + 1
                self._last_t = t
            else:
                step = (self.last_step or -1) + 1
                self._last_t = step * self.dt
            if not (math.isfinite(u) and math.isfinite(current)) or not (
                0.0 <= current <= ph.current_max
            ):
                self.stats.rejected += 1
                self._advance(step, ph.x_m, 0.0)
                return
            self._advance(step, u, current)
        elif action == Action.GET_DAQ_RESPONSE:
            out = np.zeros(lay.data_size, dtype=np.float64)
            ds, do = lay.daq_sizes, lay.daq_offsets
            for i, v in ((0, ph.x_m), (1, ph.v_m), (2, 0.0), (3, ph.force), (4, self._last_t)):
                if ds[i]:
                    out[do[i]] = v
            self._schedule(out.tobytes(), self.client)
        elif action in (
            Action.GET_FORCE,
            Action.GET_DISP,
            Action.GET_VEL,
            Action.GET_TANGENT_STIFF,
        ):
            out = np.zeros(lay.data_size, dtype=np.float64)
            out[0] = {
                Action.GET_FORCE: ph.force,
                Action.GET_DISP: ph.x_m,
                Action.GET_VEL: ph.v_m,
                Action.GET_TANGENT_STIFF: ph.tangent_stiffness(),
            }[Action(action)]
            self._schedule(out.tobytes(), self.client)
        elif action == Action.DIE:
            log.info("rig emulator: GenericTCP client said DIE")
            self._drop_client()
        # OPEN, SETUP, EXECUTE, COMMIT_STATE, SHUTDOWN and unknown codes: nothing to do
