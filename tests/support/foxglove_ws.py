"""A minimal Foxglove WebSocket client for the tests and the loop benchmark.

It speaks the protocol as the Foxglove app does (after the ws-protocol specification): it
offers the subprotocols ``foxglove.sdk.v1`` and ``foxglove.websocket.v1`` (the same protocol
under its old name), reads the server's ``serverInfo`` and ``advertise`` JSON messages, sends
``subscribe`` for the topics it wants, and decodes the binary Message Data frames — opcode
0x01, subscription id u32, timestamp u64 ns, payload, little-endian — against the channel the
subscription names: a ``json`` channel's payload is parsed, and its fields are checked
against the advertised JSON Schema (types and required fields).
"""

from __future__ import annotations

import json
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any

__all__ = ["FoxgloveClient", "Received", "SchemaMismatchError", "check_against_schema"]

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
_MESSAGE_DATA = 0x01
_HEADER = struct.Struct("<BIQ")
_JSON_TYPES: dict[str, tuple[type, ...]] = {
    "number": (int, float),
    "integer": (int,),
    "boolean": (bool,),
    "string": (str,),
    "object": (dict,),
}


class SchemaMismatchError(AssertionError):
    """A message that its channel's JSON Schema does not describe."""


def check_against_schema(msg: dict[str, Any], schema: dict[str, Any]) -> None:
    """Raise :class:`SchemaMismatchError` unless ``msg`` has the schema's required fields and every
    field it has is in the schema with the schema's type (null allowed for a number: a
    non-finite value)."""
    props = schema.get("properties", {})
    missing = set(schema.get("required", ())) - msg.keys()
    if missing:
        raise SchemaMismatchError(f"missing required field(s) {sorted(missing)}")
    for name, value in msg.items():
        if name not in props:
            raise SchemaMismatchError(f"field {name!r} is not in the schema")
        kind = props[name].get("type")
        if value is None and kind == "number":
            continue
        ok = isinstance(value, _JSON_TYPES[kind]) and not (
            kind in ("number", "integer") and isinstance(value, bool)
        )
        if not ok:
            raise SchemaMismatchError(f"field {name!r} = {value!r} is not a JSON {kind}")


@dataclass
class Received:
    """One decoded Message Data frame."""

    topic: str
    timestamp_ns: int
    message: dict[str, Any]


@dataclass
class FoxgloveClient:
    """Connects, subscribes to ``topics`` once they are advertised, and collects messages.

    Parameters
    ----------
    url
        ``ws://host:port``.
    topics
        Topics to subscribe to.
    keep
        Keep the decoded messages (False: only count them, as the benchmark does).
    """

    url: str
    topics: tuple[str, ...] = ("/rths/step",)
    keep: bool = True
    server_info: dict[str, Any] | None = None
    server_infos: list[dict[str, Any]] = field(default_factory=list)
    """Every serverInfo (a new one comes when the server starts a new session)."""
    subprotocol: str | None = None
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)
    """Advertised channels by id."""
    received: list[Received] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)
    subscribed: threading.Event = field(default_factory=threading.Event)
    _subs: dict[int, int] = field(default_factory=dict)
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def start(self, connect_timeout_s: float = 30.0) -> FoxgloveClient:
        """Connect (retrying until ``connect_timeout_s`` while the server starts) and read on
        a thread."""
        from websockets.sync.client import connect

        end = time.monotonic() + connect_timeout_s
        while True:
            try:
                ws = connect(self.url, subprotocols=list(SUBPROTOCOLS), open_timeout=5)  # type: ignore[arg-type]
                break
            except OSError:
                if time.monotonic() > end:
                    raise
                time.sleep(0.1)
        self.subprotocol = ws.subprotocol
        self._thread = threading.Thread(target=self._read, args=(ws,), daemon=True)
        self._thread.start()
        return self

    def _read(self, ws: Any) -> None:
        from websockets.exceptions import ConnectionClosed

        with ws:
            next_sub = 1
            while not self._stop.is_set():
                try:
                    frame = ws.recv(timeout=0.1)
                except TimeoutError:
                    continue
                except ConnectionClosed:
                    return
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    op = msg.get("op")
                    if op == "serverInfo":
                        self.server_info = msg
                        self.server_infos.append(msg)
                    elif op == "advertise":
                        subs = []
                        for ch in msg["channels"]:
                            self.channels[ch["id"]] = ch
                            if ch["topic"] in self.topics:
                                subs.append({"id": next_sub, "channelId": ch["id"]})
                                self._subs[next_sub] = ch["id"]
                                next_sub += 1
                        if subs:
                            ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                            self.subscribed.set()
                    continue
                self._on_binary(frame)

    def _on_binary(self, frame: bytes) -> None:
        if frame[0] != _MESSAGE_DATA:
            return
        _, sub, ts = _HEADER.unpack_from(frame)
        ch = self.channels[self._subs[sub]]
        topic = ch["topic"]
        with self._lock:
            self.counts[topic] = self.counts.get(topic, 0) + 1
        if not self.keep:
            return
        try:
            if ch["encoding"] != "json" or ch["schemaEncoding"] != "jsonschema":
                raise SchemaMismatchError(
                    f"{topic}: encoding {ch['encoding']}/{ch['schemaEncoding']}"
                )
            msg = json.loads(frame[_HEADER.size :])
            check_against_schema(msg, json.loads(ch["schema"]))
        except (SchemaMismatchError, ValueError) as exc:
            self.errors.append(f"{topic}: {exc}")
            return
        with self._lock:
            self.received.append(Received(topic, ts, msg))

    def wait_for(self, topic: str, n: int, timeout_s: float) -> bool:
        """Wait until ``n`` messages of ``topic`` arrived."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.counts.get(topic, 0) >= n:
                return True
            time.sleep(0.02)
        return self.counts.get(topic, 0) >= n

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)

    def messages(self, topic: str) -> list[dict[str, Any]]:
        with self._lock:
            return [r.message for r in self.received if r.topic == topic]


def main(argv: list[str] | None = None) -> int:
    """``python -m tests.support.foxglove_ws URL [TOPIC ...]``: connect (retrying for 120 s),
    subscribe, count until the server closes the connection or SIGTERM, print the counts as
    JSON (the loop benchmark's viewer, in a process of its own)."""
    import signal
    import sys

    args = sys.argv[1:] if argv is None else argv
    topics = tuple(args[1:]) or ("/rths/step", "/rths/event", "/rths/status")
    client = FoxgloveClient(args[0], topics=topics, keep=False)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    client.start(connect_timeout_s=120.0)
    while not done.is_set() and client._thread is not None and client._thread.is_alive():
        done.wait(0.1)
    client.close()
    print(json.dumps({"subscribed": client.subscribed.is_set(), "received": client.counts}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
