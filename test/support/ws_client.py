"""An independent Foxglove WebSocket client (protocol foxglove.websocket.v1, docs/spec.md of
foxglove/ws-protocol), written from the spec with the `websockets` package: it knows nothing of
foxglove-sdk. Text frames are JSON with an "op"; binary frame opcode 0x01 = Message Data:
uint32 LE subscription id, uint64 LE receive time (ns), payload.

Subprotocol: the client offers "foxglove.websocket.v1" (the spec's name) and "foxglove.sdk.v1",
the name the same v1 protocol has in foxglove-sdk (0.30 accepts only the latter and answers HTTP
400 "Missing expected sec-websocket-protocol header" to a client offering only the former; the
Foxglove app offers both). The frames are parsed exactly as the v1 spec describes them."""
from __future__ import annotations

import asyncio
import base64
import json
import struct
import time

SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")
OP_MESSAGE_DATA = 0x01


class FoxgloveClient:
    def __init__(self, url: str):
        self.url = url
        self.server_info: dict | None = None
        self.channels: dict[int, dict] = {}          # channel id -> advertised channel
        self.subscriptions: dict[int, int] = {}      # subscription id -> channel id
        self.messages: list[tuple[str, int, bytes]] = []  # (topic, receive time ns, payload)
        self.statuses: list[dict] = []
        self.ws = None

    async def __aenter__(self):
        import websockets

        self.ws = await websockets.connect(self.url, subprotocols=list(SUBPROTOCOLS), max_size=None)
        assert self.ws.subprotocol in SUBPROTOCOLS, f"server chose subprotocol {self.ws.subprotocol!r}"
        return self

    async def __aexit__(self, *exc):
        await self.ws.close()

    def _handle(self, frame) -> None:
        if isinstance(frame, str):
            msg = json.loads(frame)
            op = msg.get("op")
            if op == "serverInfo":
                self.server_info = msg
            elif op == "advertise":
                for ch in msg["channels"]:
                    self.channels[int(ch["id"])] = ch
            elif op == "unadvertise":
                for cid in msg["channelIds"]:
                    self.channels.pop(int(cid), None)
            elif op == "status":
                self.statuses.append(msg)
            return
        data = bytes(frame)
        if data[0] != OP_MESSAGE_DATA:
            return
        sub_id, log_time = struct.unpack_from("<IQ", data, 1)
        channel = self.channels[self.subscriptions[sub_id]]
        self.messages.append((channel["topic"], log_time, data[13:]))

    async def pump(self, until, timeout: float) -> bool:
        """Read frames until `until()` is true or `timeout` s passed; the final value of until()."""
        end = time.monotonic() + timeout
        while not until():
            left = end - time.monotonic()
            if left <= 0:
                return False
            try:
                frame = await asyncio.wait_for(self.ws.recv(), timeout=min(left, 0.5))
            except asyncio.TimeoutError:
                continue
            self._handle(frame)
        return True

    def channel_of(self, topic: str) -> dict | None:
        for ch in self.channels.values():
            if ch["topic"] == topic:
                return ch
        return None

    async def subscribe(self, topics) -> None:
        subs = []
        for topic in topics:
            ch = self.channel_of(topic)
            sub_id = len(self.subscriptions) + 1
            self.subscriptions[sub_id] = int(ch["id"])
            subs.append({"id": sub_id, "channelId": int(ch["id"])})
        await self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    async def unsubscribe_all(self) -> None:
        await self.ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": list(self.subscriptions)}))
        self.subscriptions.clear()

    def of(self, topic: str) -> list[tuple[int, bytes]]:
        return [(t, p) for tp, t, p in self.messages if tp == topic]


def schema_text(channel: dict) -> str:
    """The advertised schema as text (ros2msg is sent as plain text; binary encodings as base64)."""
    schema = channel["schema"]
    if channel.get("schemaEncoding") in ("protobuf", "flatbuffer"):
        return base64.b64decode(schema).decode()
    return schema


def decoder(channel: dict):
    """A CDR decoder built only from the advertised schema (mcap_ros2's dynamic ros2msg parser)."""
    from mcap_ros2._dynamic import generate_dynamic

    types = generate_dynamic(channel["schemaName"], schema_text(channel))
    return types[channel["schemaName"]]
