"""A Foxglove WebSocket endpoint carrying ROS 2 topics as ros2msg/cdr channels (foxglove-sdk).

The foxglove-sdk package runs the server (protocol foxglove.websocket.v1, Rust, its own threads).
One channel per topic: message encoding "cdr", schema encoding "ros2msg", schema name
"pkg/msg/Type" and schema text exactly what our bag writer stores (hexo_motion.bag.schema, i.e.
what rosbag2 writes), so Foxglove decodes live data and our bags the same way, and one layout
(config/foxglove/hexo.json) serves both. Messages are forwarded as their serialized CDR bytes
(no deserialization here).

    ep = FoxgloveEndpoint(host="127.0.0.1", port=8765)
    ep.add_topic("/hexo/status", "hexo_msgs/msg/ExoStatus")      # advertised to every client
    ep.publish("/hexo/status", cdr_bytes, log_time_ns)           # dropped while no client subscribes
    ep.close()

No rclpy here (the node nodes/foxglove_bridge_node.py does the ROS side). `host` defaults to the
loopback interface; all interfaces ("0.0.0.0") only when asked for.
"""
from __future__ import annotations

import collections
import threading

from ..bag.schema import message_definition, normalize_type_name

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765


class EndpointError(ValueError):
    """A topic that cannot be carried (no ros2msg definition installed, bad name)."""


class FoxgloveEndpoint:
    """The server, its channels by topic, and counters (published / dropped per reason)."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, name: str = "hexo"):
        import foxglove

        if not isinstance(host, str) or not host:
            raise EndpointError(f"host must be an interface address, got {host!r}")
        if not (0 <= int(port) <= 65535):
            raise EndpointError(f"port must be in 0..65535 (0 = any free port), got {port}")
        self._foxglove = foxglove
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name=name, host=host, port=int(port), context=self.context)
        except RuntimeError as exc:  # FoxgloveError: port in use, bad address
            raise EndpointError(f"cannot listen on {host}:{port}: {exc}") from None
        self.host = host
        self.channels: dict[str, object] = {}
        self.types: dict[str, str] = {}
        self.published = collections.Counter()
        self.dropped = collections.Counter()
        self._lock = threading.Lock()

    @property
    def port(self) -> int:
        """The port the server listens on (the one chosen when constructed with port 0)."""
        return int(self.server.port)

    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def add_topic(self, topic: str, type_name: str) -> int:
        """Advertise `topic` of ROS type `type_name`; its channel id. Same type twice: the same channel."""
        try:
            canonical = normalize_type_name(type_name)
        except ValueError as exc:
            raise EndpointError(str(exc)) from None
        with self._lock:
            if topic in self.channels:
                if self.types[topic] != canonical:
                    raise EndpointError(f"topic {topic} is already carried as {self.types[topic]}, not {canonical}")
                return self.channels[topic].id()
            definition = message_definition(canonical)
            if definition.encoding != "ros2msg":
                raise EndpointError(f"no .msg definition of {canonical} installed (encoding {definition.encoding})")
            schema = self._foxglove.Schema(name=canonical, encoding="ros2msg", data=definition.text.encode("utf-8"))
            channel = self._foxglove.Channel(topic, schema=schema, message_encoding="cdr", context=self.context)
            self.channels[topic] = channel
            self.types[topic] = canonical
            return channel.id()

    def subscribed(self, topic: str) -> bool:
        """True while some client is subscribed to the topic's channel."""
        channel = self.channels.get(topic)
        return channel is not None and channel.has_sinks()

    def publish(self, topic: str, data: bytes, log_time_ns: int) -> bool:
        """Forward one serialized CDR message; False (counted in `dropped`) when not sent."""
        channel = self.channels.get(topic)
        if channel is None:
            self.dropped["unknown_topic"] += 1
            return False
        if not channel.has_sinks():
            self.dropped["no_subscriber"] += 1
            return False
        if not isinstance(data, (bytes, bytearray, memoryview)):
            self.dropped["not_bytes"] += 1
            return False
        channel.log(bytes(data), log_time=int(log_time_ns))
        self.published[topic] += 1
        return True

    def close(self) -> None:
        for channel in list(self.channels.values()):
            try:
                channel.close()
            except Exception:  # closing is best effort at shutdown
                pass
        self.server.stop()
