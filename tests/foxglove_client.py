"""A minimal client of the Foxglove WebSocket protocol, written from its published spec.

``foxglove.websocket.v1`` (github.com/foxglove/ws-protocol, ``docs/spec.md``):
the client opens a WebSocket asking for the protocol's subprotocol; the server
sends the JSON text messages ``serverInfo`` then ``advertise`` (channels: id,
topic, encoding, schemaName, schema, schemaEncoding); the client sends
``subscribe`` (subscriptions: its own id and a channel id); the server sends
binary messages, the first byte their opcode: 0x01 Message Data (uint32
subscription id, uint64 log time [ns], the payload), 0x02 Time (uint64 [ns]);
all little-endian. foxglove-sdk serves these messages under the subprotocol
name ``foxglove.sdk.v1``, so the client asks for both names. It shares no code
with the server (foxglove-sdk) nor with ours; the messages are decoded by
mcap-ros2-support from the advertised schema text alone.
"""
from __future__ import annotations

import json
import struct
import time
from contextlib import contextmanager

from mcap_ros2._dynamic import generate_dynamic
from websockets.sync.client import ClientConnection, connect

SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")
MESSAGE_DATA, TIME = 0x01, 0x02


class Client:
    def __init__(self, ws: ClientConnection):
        self.ws = ws
        self.server_info: dict | None = None
        self.channels: dict[str, dict] = {}          # topic -> advertised channel
        self.subscriptions: dict[int, str] = {}      # subscription id -> topic
        self.messages: dict[str, list[tuple[int, bytes]]] = {}   # topic -> (log time, payload)
        self.times: list[int] = []
        self._decoders: dict[str, object] = {}

    def _handle(self, frame) -> None:
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg["op"] == "serverInfo":
                self.server_info = msg
            elif msg["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in msg["channels"]})
            return
        if frame[0] == MESSAGE_DATA:
            sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
            self.messages.setdefault(self.subscriptions[sub_id], []).append(
                (log_time, bytes(frame[13:])))
        elif frame[0] == TIME:
            self.times.append(struct.unpack_from("<Q", frame, 1)[0])

    def receive_until(self, done, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not done():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            try:
                self._handle(self.ws.recv(timeout=left))
            except TimeoutError:
                return False
        return True

    def subscribe(self, *topics: str) -> None:
        subs = []
        for topic in topics:
            sub_id = len(self.subscriptions) + 1
            self.subscriptions[sub_id] = topic
            subs.append({"id": sub_id, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def decode(self, topic: str, payload: bytes):
        """The message, by a decoder generated from the channel's advertised schema."""
        channel = self.channels[topic]
        name = channel["schemaName"]
        if name not in self._decoders:
            self._decoders[name] = generate_dynamic(name, channel["schema"])[name]
        return self._decoders[name](payload)


#: [s] How long leaving waits for the server's close frame. A client that stopped reading
#: gets it only after the megabytes queued before it, so it never comes in time: the
#: connection is then dropped (websockets' default, 10 s, was only waited out).
CLOSE_TIMEOUT = 1.0


@contextmanager
def connected(url: str, timeout: float):
    """A :class:`Client` of the server at ``url``, retried until it is up or ``timeout``."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            ws = connect(url, subprotocols=list(SUBPROTOCOLS), open_timeout=2.0, max_size=None,
                         close_timeout=CLOSE_TIMEOUT)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
    with ws:
        yield Client(ws)
