"""The ``openfresco`` rig backend: OpenFresco's GenericTCP protocol, rths as the client.

rths takes the place of OpenFresco's ``ECGenericTCP`` experimental control (layout and checks in
:mod:`messages.openfresco`), so a controller that already serves OpenFresco can be driven by
rths: on configure it connects and sends the 11 sizes; per step it sends one
``setTrialResponse`` record (u_c, the damper current, t_k) and one ``getDaqResponse`` record,
and reads one answer record (x_m, v_m, F, the t_k it answers); on cleanup it sends ``DIE``.

The stream is ordered, so an answer that misses its step's timeout arrives at a later step: its
time echo is older than the request's and it is discarded (counted LATE). A NaN or infinite
value discards the record (NON_FINITE). A closed connection is a hardware fault: the bridge
trips at once (the rig can no longer be commanded, so nothing is left to ramp).
"""

from __future__ import annotations

import select
import socket
import time
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from daemon.lifecycle import ReturnType
from daemon.rig.interface import RigBackend
from messages.codes import Reason
from messages.openfresco import CTRL_SIZES, DAQ_SIZES, Action, encode_sizes, layout
from messages.rig_udp import UdpRejectReason

if TYPE_CHECKING:
    from daemon.config.root import RthsConfig

__all__ = ["OpenFrescoBridge"]

# where rths's channels sit (CTRL_SIZES = disp 1, force 1, time 1; DAQ_SIZES = disp, vel,
# force, time 1 each)
_LAYOUT = layout(CTRL_SIZES, DAQ_SIZES, 256)
_C_DISP, _C_FORCE, _C_TIME = (
    _LAYOUT.ctrl_offsets[0],
    _LAYOUT.ctrl_offsets[3],
    _LAYOUT.ctrl_offsets[4],
)
_D_DISP, _D_VEL, _D_FORCE, _D_TIME = (
    _LAYOUT.daq_offsets[0],
    _LAYOUT.daq_offsets[1],
    _LAYOUT.daq_offsets[3],
    _LAYOUT.daq_offsets[4],
)


class OpenFrescoBridge(RigBackend):
    """The rig behind an OpenFresco GenericTCP server."""

    NAME: ClassVar[str] = "openfresco"
    HARDWARE: ClassVar[bool] = True

    def __init__(self, cfg: RthsConfig) -> None:
        super().__init__(cfg)
        self.settings = cfg.rig.openfresco
        n = self.settings.data_size
        self.data_size = n
        self.record_bytes = 8 * n
        self.timeout_s = self.settings.reply_timeout_ms * 1e-3
        self.sock: socket.socket | None = None
        self._out = np.zeros(2 * n, dtype=np.float64)  # setTrialResponse + getDaqResponse
        self._out[n] = float(Action.GET_DAQ_RESPONSE)
        self._buf = bytearray()
        self._closed = False

    # -- lifecycle -----------------------------------------------------------------------------

    def on_configure(self) -> ReturnType:
        s = self.settings
        try:
            sock = socket.create_connection((s.host, s.port), timeout=s.connect_timeout_s)
        except OSError as exc:
            self.error_message = f"openfresco server {s.host}:{s.port}: {exc}"
            return ReturnType.ERROR
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.sendall(encode_sizes(CTRL_SIZES, DAQ_SIZES, self.data_size))
            sock.setblocking(False)
        except OSError as exc:
            sock.close()
            self.error_message = f"openfresco server {s.host}:{s.port}: {exc}"
            return ReturnType.ERROR
        self.sock = sock
        self._closed = False
        self._buf.clear()
        return ReturnType.OK

    def on_activate(self) -> ReturnType:
        self._buf.clear()
        self._drain()
        return ReturnType.OK

    def on_deactivate(self) -> ReturnType:
        # hold where it is, with zero current (a trial record, no answer awaited)
        if not self._closed:
            self._send_records(self.state.step + 1, self.state.u_sent, 0.0, with_daq=False)
        return ReturnType.OK

    def on_cleanup(self) -> ReturnType:
        sock = self.sock
        if sock is not None:
            if not self._closed:
                rec = np.zeros(self.data_size, dtype=np.float64)
                rec[0] = float(Action.DIE)
                try:
                    sock.setblocking(True)
                    sock.settimeout(0.5)
                    sock.sendall(rec.tobytes())
                except OSError:
                    pass
            sock.close()
            self.sock = None
        return ReturnType.OK

    def on_error(self) -> ReturnType:
        return self.on_cleanup()

    # -- per step ------------------------------------------------------------------------------

    def _drain(self) -> None:
        sock = self.sock
        if sock is None:
            return
        while True:
            try:
                data = sock.recv(65536)
            except (BlockingIOError, OSError):
                return
            if not data:
                self._closed = True
                return

    def _send_records(self, step: int, u: float, current: float, with_daq: bool) -> bool:
        sock = self.sock
        if sock is None:
            self.error_message = "openfresco bridge not configured"
            return False
        out = self._out
        out[0] = float(Action.SET_TRIAL_RESPONSE)
        out[_C_DISP] = u
        out[_C_FORCE] = current
        out[_C_TIME] = step * self.dt
        view = memoryview(out.data).cast("B")
        data = view if with_daq else view[: self.record_bytes]
        try:
            while data:
                try:
                    n = sock.send(data)
                except BlockingIOError:
                    select.select((), (sock.fileno(),), (), self.timeout_s)
                    continue
                data = data[n:]
        except (BrokenPipeError, ConnectionResetError) as exc:
            self._link_lost(step, f"send: {exc}")
        except OSError as exc:
            self.error_message = f"openfresco send: {exc}"
            return False
        return True

    def _link_lost(self, step: int, why: str) -> None:
        if not self._closed:
            self._closed = True
            self._trip(step, Reason.HARDWARE_ERROR, 0.0, f"openfresco connection lost ({why})")

    def _send(self, step: int, u: float, current: float, safe_stop: bool) -> bool:
        if self._closed:
            return True  # tripped already: nothing can reach the rig
        return self._send_records(step, u, current, with_daq=True)

    def _receive(self) -> bool | None:
        sock = self.sock
        if sock is None:
            self.error_message = "openfresco bridge not configured"
            return None
        st = self.state
        if self._closed:
            return False
        t_k = st.step * self.dt
        half = 0.5 * self.dt
        need = self.record_bytes
        buf = self._buf
        deadline = time.monotonic() + self.timeout_s
        fd = sock.fileno()
        got = False
        while not got:
            while len(buf) >= need and not got:
                rec = np.frombuffer(bytes(buf[:need]), dtype=np.float64)
                del buf[:need]
                x, v, f, t = rec[_D_DISP], rec[_D_VEL], rec[_D_FORCE], rec[_D_TIME]
                s = x + v + f + t
                if s - s != 0.0:
                    self._reject(
                        st.step,
                        UdpRejectReason.NON_FINITE.name,
                        f"daq x={x}, v={v}, F={f}, t={t}",
                    )
                elif t < t_k - half:
                    self._reject(
                        st.step,
                        UdpRejectReason.LATE.name,
                        f"answer for t = {t:.6f} s at {t_k:.6f} s",
                    )
                elif t > t_k + half:
                    self._reject(
                        st.step,
                        UdpRejectReason.UNSOLICITED.name,
                        f"answer for t = {t:.6f} s at {t_k:.6f} s",
                    )
                else:
                    st.x_m, st.v_m, st.force = float(x), float(v), float(f)
                    st.current = st.current_cmd  # GenericTCP has no current channel back
                    st.status = 0
                    got = True
            if got:
                break
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                break
            r, _, _ = select.select((fd,), (), (), remaining)
            if not r:
                break
            try:
                data = sock.recv(65536)
            except BlockingIOError:
                continue
            except (ConnectionResetError, BrokenPipeError) as exc:
                self._link_lost(st.step, f"receive: {exc}")
                break
            except OSError as exc:
                self.error_message = f"openfresco receive: {exc}"
                return None
            if not data:
                self._link_lost(st.step, "closed by the server")
                break
            buf += data
        return got
