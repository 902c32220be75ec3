"""A Foxglove WebSocket client for tests: what Foxglove itself does when it opens a live connection.

It connects (to a server known to be up: its liveliness token or its first line seen), reads ``advertise``
messages, subscribes to channels, and decodes each binary ``messageData`` with the channel's advertised
schema: JSON as JSON, protobuf with the message class built from the advertised ``FileDescriptorSet``.
Loopback only; every wait is bounded.
"""

from __future__ import annotations

import base64
import contextlib
import json
import struct
import time
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.json_format import MessageToDict
from websockets.sync.client import ClientConnection, connect

DEADLINE = 20.0
SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 1  # binary opcode of a server's message


def protobuf_decoder(schema_name: str, descriptor_set: bytes) -> Any:
    """A function from a message's bytes to a dict, for a protobuf schema given as a FileDescriptorSet."""
    files = descriptor_pb2.FileDescriptorSet.FromString(descriptor_set)
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))

    def decode(data: bytes) -> dict[str, Any]:
        return MessageToDict(cls.FromString(data), preserving_proto_field_name=True)

    return decode


class FoxgloveClient:
    def __init__(self, host: str, port: int, deadline: float = DEADLINE) -> None:
        self._stack = contextlib.ExitStack()
        url = f"ws://{host}:{port}"
        protocols: list[Any] = [SUBPROTOCOL]  # websockets types them as its own Subprotocol (a str)
        self.ws: ClientConnection = self._stack.enter_context(
            connect(url, subprotocols=protocols, open_timeout=deadline)
        )
        self.server_info: dict[str, Any] = {}
        self.channels: dict[str, dict[str, Any]] = {}  # topic -> advertised channel
        self._by_sub: dict[int, dict[str, Any]] = {}
        self._next_sub = 1

    def close(self) -> None:
        self._stack.close()

    def __enter__(self) -> FoxgloveClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _text(self, raw: str) -> None:
        msg = json.loads(raw)
        if msg.get("op") == "serverInfo":
            self.server_info = msg
        elif msg.get("op") == "advertise":
            for ch in msg["channels"]:
                self.channels[ch["topic"]] = ch

    def advertised(self, topics: set[str], deadline: float = DEADLINE) -> dict[str, dict[str, Any]]:
        """The advertised channels, once all of ``topics`` are among them."""
        end = time.monotonic() + deadline
        while not topics <= set(self.channels):
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError(f"not advertised: {sorted(topics - set(self.channels))}")
            raw = self.ws.recv(timeout=left)
            if isinstance(raw, str):
                self._text(raw)
        return self.channels

    def subscribe(self, topic: str) -> None:
        ch = self.channels[topic]
        sub = self._next_sub
        self._next_sub += 1
        self._by_sub[sub] = ch
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": sub, "channelId": ch["id"]}]}))

    def decode(self, ch: dict[str, Any], data: bytes) -> Any:
        if ch["encoding"] == "json":
            return json.loads(data)
        assert ch["encoding"] == "protobuf" and ch["schemaEncoding"] == "protobuf"
        return protobuf_decoder(ch["schemaName"], base64.b64decode(ch["schema"]))(data)

    def next_message(self, deadline: float = DEADLINE) -> tuple[str, bytes, Any]:
        """The next message of a subscribed channel: (topic, its bytes, decoded)."""
        end = time.monotonic() + deadline
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError("no message came")
            raw = self.ws.recv(timeout=left)
            if isinstance(raw, str):
                self._text(raw)
                continue
            op, sub, _log_time = struct.unpack_from("<BIQ", raw)
            if op != MESSAGE_DATA or sub not in self._by_sub:
                continue
            ch = self._by_sub[sub]
            data = raw[13:]
            return ch["topic"], data, self.decode(ch, data)

    def wait_for(self, topic: str, predicate: Any, deadline: float = DEADLINE) -> Any:
        """The first decoded message on ``topic`` for which ``predicate`` holds."""
        end = time.monotonic() + deadline
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no message on {topic} as expected")
            t, _, msg = self.next_message(left)
            if t == topic and predicate(msg):
                return msg
