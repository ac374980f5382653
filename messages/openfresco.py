"""OpenFresco's GenericTCP protocol, and the channel map rths uses on it; the single definition.

Checked against the OpenFresco sources (aschellenberg74/OpenFresco):

- ``SRC/experimentalControl/ECGenericTCP.cpp``: ``setup()`` sends an ``ID`` of
  ``2·OF_Resp_All + 1 = 11`` ints with ``sendID`` — the control sizes (disp, vel, accel,
  force, time), the daq sizes in the same order, then ``dataSize``; ``control()`` sets
  ``sData[0] = OF_RemoteTest_setTrialResponse`` and sends the ``dataSize`` doubles whose
  control vectors start at element 1, in the order disp, vel, accel, force, time;
  ``acquire()`` sets ``sData[0] = OF_RemoteTest_getDaqResponse`` in the same buffer (the
  control vectors stay in it), sends it, then receives ``dataSize`` doubles whose daq vectors
  start at element 0, in the same order; the destructor sends ``OF_RemoteTest_DIE``. One answer
  per getDaqResponse, nothing else on the socket (an optional init file is sent as text lines
  only when ``-initFile`` is given; rths never sends one). Nothing in an answer identifies its
  request: answers are matched by their order. ``setup()`` waits for the operator (Enter) after
  the sizes, then does one ``control()`` + ``acquire()`` and waits again.
- ``-udp`` makes the channel an OpenSees ``UDP_Socket`` instead of a ``TCP_Socket``: the client's
  ``setUpConnection`` sends one byte (``'a'``) and waits for one byte back (the server sends
  ``'b'``); then every ``sendID``/``sendVector`` is one datagram (up to ``MAX_UDP_DATAGRAM`` =
  9126 bytes, so a record of up to 1140 doubles).
- ``SRC/FrescoGlobals.h`` (OpenFresco 2.7.2): the action codes below and
  ``OF_Network_dataSize = 256``.
- OpenSees ``TCP_Socket``/``UDP_Socket`` (``setUpConnection``/``sendID``/``sendVector``): ints
  and doubles go in the host's native byte order with no framing; the endianness handshake runs
  only when the socket is built with ``checkEndianness``, which ``ECGenericTCP`` does not do.

So the stream is: 11 × int32, then fixed-size records of ``dataSize`` float64, native-endian.
rths (the client, in ECGenericTCP's place) puts its quantities where a :class:`ChannelMap`
says — each a response vector and an element of it (``"disp"``, ``"force[1]"``), or none —
and sends the sizes that map implies. The default map::

    control  disp  = [u_c]      actuator displacement command (m)
             force = [current]  damper coil current command (A)
             time  = [t_k]      step time k·dt (s)
    daq      disp  = [x_m]      measured actuator displacement (m)
             vel   = [v_m]      measured actuator velocity (m/s)
             force = [F]        measured damper force (N), positive resisting extension
             time  = [t]        the server's time of the measurement (s)
"""

from __future__ import annotations

import re
import struct
from collections.abc import Iterable, Mapping
from enum import IntEnum
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "CONTROL_QUANTITIES",
    "CTRL_SIZES",
    "DAQ_QUANTITIES",
    "DAQ_SIZES",
    "DEFAULT_CONTROL",
    "DEFAULT_DAQ",
    "DEFAULT_DATA_SIZE",
    "DEFAULT_PORT",
    "MAX_UDP_RECORD",
    "RESP_NAMES",
    "SIZES_COUNT",
    "UDP_HELLO",
    "UDP_HELLO_REPLY",
    "Action",
    "Channel",
    "ChannelMap",
    "DaqLayout",
    "SizesRejection",
    "decode_sizes",
    "encode_sizes",
    "layout",
    "new_record",
    "parse_channel",
    "record_bytes",
]


class Action(IntEnum):
    """Element 0 of a client's record: what the server is asked to do (FrescoGlobals.h)."""

    OPEN = 1
    SETUP = 2
    SET_TRIAL_RESPONSE = 3
    """Control vectors follow from element 1; no answer."""
    EXECUTE = 4
    COMMIT_STATE = 5
    GET_DAQ_RESPONSE = 6
    """The server answers one record: the daq vectors from element 0."""
    GET_DISP = 7
    GET_VEL = 8
    GET_ACCEL = 9
    GET_FORCE = 10
    """The server answers one record: the daq force vector from element 0."""
    GET_TIME = 11
    GET_INITIAL_STIFF = 12
    GET_TANGENT_STIFF = 13
    """The server answers one record: the tangent stiffness matrix (row-major) from element 0."""
    GET_DAMP = 14
    GET_MASS = 15
    SHUTDOWN = 98
    DIE = 99
    """The client is leaving; the server closes the connection (no answer)."""


RESP_NAMES: tuple[str, ...] = ("disp", "vel", "accel", "force", "time")
"""OpenFresco's response types, in the order of every size vector (OF_Resp_Disp … Time)."""
SIZES_COUNT = 2 * len(RESP_NAMES) + 1
"""Int32 values the client sends first: control sizes, daq sizes, dataSize (11)."""
DEFAULT_DATA_SIZE = 256
"""OF_Network_dataSize: doubles per record."""
DEFAULT_PORT = 8090
"""The GenericTCP server's port unless configured otherwise (``rig.openfresco.port``,
``rths rig-emulator --protocol openfresco``)."""
MAX_UDP_RECORD = 9126 // 8
"""Most doubles per record over UDP: one record is one datagram of at most OpenSees'
MAX_UDP_DATAGRAM (9126 bytes)."""
UDP_HELLO = b"a"
"""The one byte an OpenSees UDP_Socket client sends first."""
UDP_HELLO_REPLY = b"b"
"""The one byte the server answers it with."""

CONTROL_QUANTITIES: tuple[str, ...] = ("u_c", "current", "time")
"""What rths can send: actuator command (m), coil current (A), step time t_k (s)."""
DAQ_QUANTITIES: tuple[str, ...] = ("x_m", "v_m", "force", "current", "time")
"""What rths can read: displacement (m), velocity (m/s), force (N), coil current (A), time (s)."""
DEFAULT_CONTROL: dict[str, str] = {"u_c": "disp", "current": "force", "time": "time"}
"""The default control map."""
DEFAULT_DAQ: dict[str, str] = {
    "x_m": "disp",
    "v_m": "vel",
    "force": "force",
    "current": "none",
    "time": "time",
}
"""The default daq map."""

CTRL_SIZES: tuple[int, int, int, int, int] = (1, 0, 0, 1, 1)
"""Control sizes of the default map: disp [u_c], force [current], time [t_k]."""
DAQ_SIZES: tuple[int, int, int, int, int] = (1, 1, 0, 1, 1)
"""Daq sizes of the default map: disp [x_m], vel [v_m], force [F], time [t]."""

_SIZES = struct.Struct("=11i")


def encode_sizes(ctrl: tuple[int, ...], daq: tuple[int, ...], data_size: int) -> bytes:
    """The 11 native int32 the client sends after connecting."""
    if len(ctrl) != 5 or len(daq) != 5:
        raise ValueError("control and daq sizes have five entries each")
    return _SIZES.pack(*ctrl, *daq, data_size)


class SizesRejection(NamedTuple):
    """A sizes header the server cannot work with, and why."""

    detail: str


class DaqLayout(NamedTuple):
    """Where each control and daq vector sits in a record (element offsets and sizes)."""

    ctrl_sizes: tuple[int, ...]
    daq_sizes: tuple[int, ...]
    data_size: int
    ctrl_offsets: tuple[int, ...]
    """Offset of each control vector (the first at 1, after the action code)."""
    daq_offsets: tuple[int, ...]
    """Offset of each daq vector (the first at 0)."""


def _offsets(sizes: tuple[int, ...], start: int) -> tuple[int, ...]:
    out = []
    at = start
    for s in sizes:
        out.append(at)
        at += s
    return tuple(out)


def layout(ctrl: tuple[int, ...], daq: tuple[int, ...], data_size: int) -> DaqLayout:
    """The record layout of given sizes (no checks; see :func:`decode_sizes`)."""
    return DaqLayout(tuple(ctrl), tuple(daq), data_size, _offsets(ctrl, 1), _offsets(daq, 0))


def decode_sizes(data: bytes) -> DaqLayout | SizesRejection:
    """Check the 11-int header a client sent; never raises.

    A valid header has non-negative sizes, a record able to hold every control vector after
    the action code (``1 + Σ ctrl ≤ dataSize``) and every daq vector (``Σ daq ≤ dataSize``),
    and ``dataSize`` between 1 and 2**20.
    """
    if len(data) != _SIZES.size:
        return SizesRejection(f"{len(data)} bytes, the sizes header is {_SIZES.size}")
    vals = _SIZES.unpack(data)
    ctrl, daq, data_size = vals[:5], vals[5:10], vals[10]
    if any(v < 0 for v in vals):
        return SizesRejection(f"negative size in {vals}")
    if not 1 <= data_size <= 2**20:
        return SizesRejection(f"dataSize {data_size} outside 1..{2**20}")
    if 1 + sum(ctrl) > data_size or sum(daq) > data_size:
        return SizesRejection(f"vectors do not fit a record of {data_size}: ctrl {ctrl}, daq {daq}")
    return layout(ctrl, daq, data_size)


def record_bytes(data_size: int) -> int:
    """Bytes of one record of ``data_size`` float64."""
    return 8 * data_size


def new_record(data_size: int) -> NDArray[np.float64]:
    """A zeroed native-endian record of ``data_size`` float64."""
    return np.zeros(data_size, dtype=np.float64)


_CHANNEL = re.compile(r"^(disp|vel|accel|force|time)(?:\[(\d{1,4})\])?$")


class Channel(NamedTuple):
    """One element of a response vector: which vector (index into :data:`RESP_NAMES`), which
    element of it."""

    resp: int
    index: int

    def __str__(self) -> str:
        name = RESP_NAMES[self.resp]
        return name if self.index == 0 else f"{name}[{self.index}]"


def parse_channel(spec: str) -> Channel | None:
    """``"disp"``, ``"force[1]"`` → :class:`Channel`; ``"none"`` → None.

    Raises
    ------
    ValueError
        Not a response name (disp, vel, accel, force, time) with an optional ``[index]``.
    """
    if spec == "none":
        return None
    m = _CHANNEL.match(spec)
    if m is None:
        raise ValueError(
            f"{spec!r} is not a channel: disp, vel, accel, force or time, optionally with an "
            "element index such as force[1], or none"
        )
    return Channel(RESP_NAMES.index(m.group(1)), int(m.group(2) or 0))


def _sizes(channels: Iterable[Channel | None]) -> tuple[int, int, int, int, int]:
    sizes = [0] * len(RESP_NAMES)
    for c in channels:
        if c is not None:
            sizes[c.resp] = max(sizes[c.resp], c.index + 1)
    return tuple(sizes)  # type: ignore[return-value]


class ChannelMap:
    """Where rths's quantities sit in GenericTCP records, and the sizes that implies.

    Parameters
    ----------
    control
        :data:`CONTROL_QUANTITIES` → channel spec (``"disp"``, ``"force[1]"``, ``"none"``).
    daq
        :data:`DAQ_QUANTITIES` → channel spec.
    data_size
        Doubles per record.

    Raises
    ------
    ValueError
        A bad spec, an unknown quantity, two quantities on one element, u_c / x_m / force
        without a channel, or vectors that do not fit a record.
    """

    def __init__(self, control: Mapping[str, str], daq: Mapping[str, str], data_size: int) -> None:
        self.control = self._parse(control, CONTROL_QUANTITIES, "control")
        self.daq = self._parse(daq, DAQ_QUANTITIES, "daq")
        for side, need in ((self.control, ("u_c",)), (self.daq, ("x_m", "force"))):
            for q in need:
                if side[q] is None:
                    raise ValueError(f"{q} needs a channel (it cannot be none)")
        self.ctrl_sizes = _sizes(self.control.values())
        self.daq_sizes = _sizes(self.daq.values())
        if 1 + sum(self.ctrl_sizes) > data_size or sum(self.daq_sizes) > data_size:
            raise ValueError(
                f"the vectors do not fit a record of {data_size} doubles: control sizes "
                f"{self.ctrl_sizes}, daq sizes {self.daq_sizes}"
            )
        self.data_size = data_size
        self.layout = layout(self.ctrl_sizes, self.daq_sizes, data_size)

    @staticmethod
    def _parse(
        spec: Mapping[str, str], names: tuple[str, ...], side: str
    ) -> dict[str, Channel | None]:
        unknown = set(spec) - set(names)
        if unknown:
            raise ValueError(f"unknown {side} quantities {sorted(unknown)}; known: {names}")
        out: dict[str, Channel | None] = {}
        taken: dict[Channel, str] = {}
        for q in names:
            c = parse_channel(spec.get(q, "none"))
            if c is not None:
                if c in taken:
                    raise ValueError(f"{side}: {q} and {taken[c]} are both on {c}")
                taken[c] = q
            out[q] = c
        return out

    def ctrl_offset(self, quantity: str) -> int | None:
        """Element of a client's record carrying control ``quantity``, or None."""
        c = self.control[quantity]
        return None if c is None else self.layout.ctrl_offsets[c.resp] + c.index

    def daq_offset(self, quantity: str) -> int | None:
        """Element of a server's answer carrying daq ``quantity``, or None."""
        c = self.daq[quantity]
        return None if c is None else self.layout.daq_offsets[c.resp] + c.index

    def describe(self) -> str:
        """One line: ``control u_c=disp current=force time=time; daq x_m=disp …``."""

        def side(m: dict[str, Channel | None]) -> str:
            return " ".join(f"{q}={'none' if c is None else c}" for q, c in m.items())

        return f"control {side(self.control)}; daq {side(self.daq)}"
