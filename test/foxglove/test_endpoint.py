"""The Foxglove WebSocket endpoint, seen by an independent protocol client (support/ws_client.py).

1. FoxgloveEndpoint alone: channels advertised with encoding cdr / schemaEncoding ros2msg and the
   bag writer's schema text; bytes forwarded unchanged with their log time; nothing is sent
   before a client subscribes.
2. The foxglove_bridge node as a process on a live DDS graph (marker ros): it lists our topics as
   channels, a subscription gets the CDR of what a publisher in this test sent, decoded both with
   rclpy.serialization and with a decoder built from the advertised schema only.
"""
from __future__ import annotations

import asyncio
import re
import socket
import time

import pytest

pytest.importorskip("foxglove")
pytest.importorskip("websockets")
rclpy = pytest.importorskip("rclpy")

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from hexo_motion.bag.schema import message_definition  # noqa: E402
from hexo_motion.foxglove.endpoint import EndpointError, FoxgloveEndpoint  # noqa: E402
from support.bags import assert_same, to_plain  # noqa: E402  (field-by-field comparison of the bag tests)
from support.ws_client import FoxgloveClient, decoder  # noqa: E402


def reference(i: int):
    from hexo_msgs.msg import JointReference

    msg = JointReference()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 100 + i, 2_000_000 * i
    msg.joint_names = ["left_hip", "left_knee", "right_hip", "right_knee"]
    msg.position = [0.1 * i, -0.2, 0.3 + i / 7.0, 1.0 / (i + 3)]
    msg.velocity = [0.5, -0.5, 0.25 * i, 0.0]
    msg.position_sigma = [0.01, 0.02, 0.03, 0.04 + i * 1e-3]
    msg.status = i % 3
    msg.signature.link_id, msg.signature.timestamp, msg.signature.mac = 1, 1_700_000_000_000_000 + i, list(range(16))
    return msg


def status(i: int):
    from hexo_msgs.msg import ExoStatus

    msg = ExoStatus()
    msg.header.stamp.sec = 10 + i
    msg.mode, msg.mode_name = 3, "SAFE_STOP"
    msg.joint_names = ["left_hip", "left_knee", "right_hip", "right_knee"]
    msg.joint_enabled = [False, True, False, True]
    msg.safe_stop_active, msg.safe_stop_reason = True, f"REFERENCE_TIMEOUT {i}"
    return msg


def run(coro):
    return asyncio.new_event_loop().run_until_complete(coro)


def test_endpoint_advertises_ros2msg_cdr_and_forwards_bytes_unchanged():
    ep = FoxgloveEndpoint(port=0)
    try:
        assert ep.host == "127.0.0.1"   # loopback unless asked otherwise
        ep.add_topic("/hexo/reference", "hexo_msgs/msg/JointReference")
        ep.add_topic("/hexo/status", "hexo_msgs/ExoStatus")  # short form: same canonical name
        assert ep.add_topic("/hexo/status", "hexo_msgs/msg/ExoStatus") == ep.channels["/hexo/status"].id()
        with pytest.raises(EndpointError, match="already carried as hexo_msgs/msg/ExoStatus"):
            ep.add_topic("/hexo/status", "hexo_msgs/msg/GaitPhase")
        with pytest.raises(EndpointError, match="invalid ROS type name"):
            ep.add_topic("/x", "not a type")
        sent = [serialize_message(reference(i)) for i in range(20)]

        async def session():
            async with FoxgloveClient(ep.url()) as client:
                assert await client.pump(lambda: client.server_info and len(client.channels) == 2, 10)
                for topic, type_name in (("/hexo/reference", "hexo_msgs/msg/JointReference"),
                                         ("/hexo/status", "hexo_msgs/msg/ExoStatus")):
                    ch = client.channel_of(topic)
                    assert ch["encoding"] == "cdr" and ch["schemaEncoding"] == "ros2msg", ch
                    assert ch["schemaName"] == type_name
                    assert ch["schema"] == message_definition(type_name).text
                assert not ep.publish("/hexo/reference", sent[0], 1)      # nobody subscribed yet
                assert ep.dropped["no_subscriber"] == 1
                await client.subscribe(["/hexo/reference"])
                deadline = time.monotonic() + 10
                while not ep.subscribed("/hexo/reference") and time.monotonic() < deadline:
                    await asyncio.sleep(0.02)
                assert ep.subscribed("/hexo/reference") and not ep.subscribed("/hexo/status")
                for i, data in enumerate(sent):
                    assert ep.publish("/hexo/reference", data, 5_000_000_000 + i)
                assert not ep.publish("/hexo/status", serialize_message(status(0)), 1)
                assert await client.pump(lambda: len(client.messages) == len(sent), 10)
                return client.messages, client.channel_of("/hexo/reference")

        got, channel = run(session())
        assert [(t, lt) for t, lt, _ in got] == [("/hexo/reference", 5_000_000_000 + i) for i in range(20)]
        assert [p for _, _, p in got] == sent
        decode = decoder(channel)
        from hexo_msgs.msg import JointReference
        for i, (_, _, payload) in enumerate(got):
            expected = to_plain(reference(i))
            assert_same(expected, to_plain(deserialize_message(payload, JointReference)))
            assert_same(expected, to_plain(decode(payload)))
        assert ep.published["/hexo/reference"] == 20
    finally:
        ep.close()


def test_a_port_in_use_is_a_clear_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        with pytest.raises(EndpointError, match=f"cannot listen on 127.0.0.1:{s.getsockname()[1]}"):
            FoxgloveEndpoint(port=s.getsockname()[1])


@pytest.mark.ros
def test_foxglove_bridge_node_carries_the_live_graph(tmp_path):
    """The node as a process: channels for the graph topics with publishers, subscriptions get the
    published messages (reliable reference, transient-local status: a late client gets the last)."""
    from hexo_msgs.msg import ExoStatus, GaitPhase, JointReference
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

    from hexo_motion.demo.processes import NodeProcess, ros_env

    env = ros_env(domain_id=(hash(str(tmp_path)) % 90) + 130)
    import os
    os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
    context = rclpy.context.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("foxglove_test_publisher", context=context)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub_status = node.create_publisher(ExoStatus, "/hexo/status", latched)
    pub_ref = node.create_publisher(JointReference, "/hexo/reference", 100)
    pub_phase = node.create_publisher(GaitPhase, "/hexo/gait_phase", qos_profile_sensor_data)
    pub_other = node.create_publisher(GaitPhase, "/not_a_graph_topic", 10)
    pub_status.publish(status(0))
    pub_status.publish(status(1))   # the latest one is what a late subscriber gets
    proc = NodeProcess.node("hexo_motion", "foxglove_bridge", tmp_path, env,
                            params={"port": 0, "poll_period": 0.05})
    try:
        deadline = time.monotonic() + 20
        url = None
        while url is None and time.monotonic() < deadline and proc.alive():
            found = re.search(r"endpoint on (ws://127\.0\.0\.1:\d+)", proc.log_path.read_text())
            url = found.group(1) if found else None
            time.sleep(0.1)
        assert url, f"no endpoint URL in the log:\n{proc.log_tail()}"
        wanted = ("/hexo/status", "/hexo/reference", "/hexo/gait_phase")

        async def session():
            async with FoxgloveClient(url) as client:
                ok = await client.pump(lambda: all(client.channel_of(t) for t in wanted), 20)
                assert ok, f"channels {[c['topic'] for c in client.channels.values()]}"
                assert client.channel_of("/not_a_graph_topic") is None   # only graph topics by default
                for topic, type_name in zip(wanted, ("hexo_msgs/msg/ExoStatus", "hexo_msgs/msg/JointReference",
                                                     "hexo_msgs/msg/GaitPhase")):
                    ch = client.channel_of(topic)
                    assert (ch["encoding"], ch["schemaEncoding"], ch["schemaName"]) == ("cdr", "ros2msg", type_name)
                    assert ch["schema"] == message_definition(type_name).text
                await client.subscribe(["/hexo/status", "/hexo/reference"])
                # the latched status arrives on its own; references once the node subscribed on DDS
                assert await client.pump(lambda: client.of("/hexo/status"), 20), proc.log_tail()
                sent = []
                for i in range(200):
                    msg = reference(i)
                    pub_ref.publish(msg)
                    sent.append(msg)
                    await client.pump(lambda: False, 0.01)
                    if len(client.of("/hexo/reference")) >= 20 and i >= 40:
                        break
                await client.pump(lambda: len(client.of("/hexo/reference")) >= 20, 10)
                return client, sent

        client, sent = run(session())
        statuses = [deserialize_message(p, ExoStatus) for _, p in client.of("/hexo/status")]
        assert statuses[0].safe_stop_reason == "REFERENCE_TIMEOUT 1"
        refs = client.of("/hexo/reference")
        assert len(refs) >= 20
        decode = decoder(client.channel_of("/hexo/reference"))
        by_stamp = {m.header.stamp.sec: m for m in sent}
        for log_time, payload in refs:
            got = deserialize_message(payload, JointReference)
            expected = by_stamp[got.header.stamp.sec]           # one the test published, unchanged
            assert_same(to_plain(expected), to_plain(got))
            assert_same(to_plain(expected), to_plain(decode(payload)))
            assert log_time > 0
        secs = [deserialize_message(p, JointReference).header.stamp.sec for _, p in refs]
        assert secs == sorted(secs)   # reliable, in order
        assert proc.alive(), proc.log_tail()
    finally:
        rc = proc.stop()
        node.destroy_node()
        rclpy.shutdown(context=context)
    assert rc == 0, proc.log_tail()
