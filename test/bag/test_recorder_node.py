"""Recorder end to end: publisher node -> `recorder` subprocess -> SIGINT/SIGTERM -> complete bag.

Every published message must be in the finalized bag, in order and bit-identical (zero loss at a
moderate rate, reliable QoS), with the publishers' offered QoS and type hash in the metadata, and
the bag must read with rosbags and mcap_ros2 as well as with ours.
"""
import signal
import subprocess
import time

import pytest

from support.bags import node_cmd, ros_or_skip, start

pytestmark = pytest.mark.ros


@pytest.fixture()
def talker():
    ros_or_skip()
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from hexo_msgs.msg import ProMPWeights
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    context = rclpy.context.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bag_test_talker", context=context)
    pubs = {
        "/rec/joint_states": node.create_publisher(JointState, "/rec/joint_states", QoSProfile(depth=100)),
        "/rec/weights": node.create_publisher(ProMPWeights, "/rec/weights", QoSProfile(depth=10)),
        "/rec/status": node.create_publisher(String, "/rec/status", QoSProfile(
            depth=5, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.TRANSIENT_LOCAL)),
    }
    yield node, pubs
    node.destroy_node()
    rclpy.shutdown(context=context)


def _wait_subscribed(pubs, timeout=20.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if all(p.get_subscription_count() > 0 for p in pubs.values()):
            return True
        time.sleep(0.05)
    return False


def _publish(pubs, n, hz):
    from hexo_msgs.msg import ProMPWeights
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    sent = {topic: [] for topic in pubs}
    t0 = time.monotonic()
    for i in range(n):
        js = JointState()
        js.name = ["left_hip", "left_knee", "right_hip", "right_knee"]
        js.position = [i * 1e-3, -i * 1e-3, 0.25, float(i)]
        pubs["/rec/joint_states"].publish(js)
        sent["/rec/joint_states"].append(js)
        if i % 10 == 0:
            w = ProMPWeights(leg="left", num_basis=2, mean=[float(i), 1.0], version=i)
            pubs["/rec/weights"].publish(w)
            sent["/rec/weights"].append(w)
        if i % 50 == 0:
            s = String(data=f"status {i}")
            pubs["/rec/status"].publish(s)
            sent["/rec/status"].append(s)
        time.sleep(max(0.0, t0 + (i + 1) / hz - time.monotonic()))
    return sent


@pytest.mark.parametrize("signum, n", [(signal.SIGINT, 400), (signal.SIGTERM, 200)])
def test_recorder_finalizes_a_complete_bag_on_signal(talker, tmp_path, signum, n):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from hexo_motion.bag import BagReader
    from hexo_motion.bag.schema import type_description_hash
    from hexo_motion.nodes.recorder_node import type_hash_string

    node, pubs = talker
    bag = tmp_path / "rec"
    proc = start(node_cmd("recorder_node", "-o", str(bag), "--regex", "/rec/.*",
                          "--polling-interval", "50", "--chunk-size", "8192"))
    try:
        assert _wait_subscribed(pubs), "the recorder never subscribed to every topic"
        time.sleep(0.3)
        sent = _publish(pubs, n, hz=200.0)
        time.sleep(0.7)
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "closed" in out
    assert (bag / "metadata.yaml").is_file()

    reader = BagReader(bag)
    got = {topic: [] for topic in pubs}
    for message, typed in reader.typed_messages():
        got[message.topic].append(typed)
    for topic in pubs:
        assert got[topic] == sent[topic], f"{topic}: {len(got[topic])} of {len(sent[topic])} recorded"

    topics = reader.topics()
    status = topics["/rec/status"].offered_qos_profiles
    assert [(q["reliability"], q["durability"]) for q in status] == [("best_effort", "transient_local")]
    assert topics["/rec/joint_states"].offered_qos_profiles[0]["reliability"] == "reliable"
    endpoint = node.get_publishers_info_by_topic("/rec/weights")[0]
    assert topics["/rec/weights"].type_hash == type_hash_string(endpoint)
    assert topics["/rec/weights"].type_hash == type_description_hash("hexo_msgs/msg/ProMPWeights")

    total = sum(len(v) for v in sent.values())
    with AnyReader([bag], default_typestore=get_typestore(Stores.EMPTY)) as other:
        assert sum(1 for _ in other.messages(connections=other.connections)) == total
    decoded = 0
    for f in reader.files:
        with open(f, "rb") as stream:
            for _s, _c, _m, msg in make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                decoded += 1
    assert decoded == total


def test_recorder_rejects_an_existing_output_folder(tmp_path):
    ros_or_skip()
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "file").write_text("x")
    proc = subprocess.run(node_cmd("recorder_node", "-o", str(tmp_path / "taken")),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0 and "already exists" in proc.stderr


def test_play_then_record_preserves_every_message_byte_for_byte(tmp_path):
    """bag_player -> DDS -> recorder: the re-recorded bag holds the same CDR payloads, in order."""
    ros_or_skip()
    from sensor_msgs.msg import JointState

    from hexo_motion.bag import BagReader, Rosbag2McapWriter

    source = tmp_path / "source"
    with Rosbag2McapWriter(source) as w:
        w.add_topic("/rt/js", "sensor_msgs/msg/JointState")
        for i in range(100):
            w.write_message("/rt/js", JointState(name=["left_knee"], position=[i * 0.1]), 10**9 + i * 10**7)
    copy = tmp_path / "copy"
    recorder = start(node_cmd("recorder_node", "-o", str(copy), "--topics", "/rt/js",
                              "--polling-interval", "50"))
    try:
        player = subprocess.run(node_cmd("player_node", str(source), "--rate", "5", "--delay", "0.3",
                                         "--wait-for-subscribers", "30"),
                                capture_output=True, text=True, timeout=60)
        assert player.returncode == 0, player.stderr
        time.sleep(0.5)
        recorder.send_signal(signal.SIGINT)
        out, err = recorder.communicate(timeout=30)
    finally:
        if recorder.poll() is None:
            recorder.kill()
    assert recorder.returncode == 0, err
    original = [m.data for m in BagReader(source).messages()]
    recorded = list(BagReader(copy).messages())
    assert [m.data for m in recorded] == original
    assert [m.log_time for m in recorded] == sorted(m.log_time for m in recorded)


def test_recorder_with_sim_time_stamps_with_the_players_clock(tmp_path):
    """--use-sim-time: log times come from /clock (bag time), and discovery still runs before
    /clock flows (a ROS-clock discovery timer would miss the first messages)."""
    ros_or_skip()
    from sensor_msgs.msg import JointState

    from hexo_motion.bag import BagReader, Rosbag2McapWriter

    source = tmp_path / "source"
    t0 = 50 * 10**9
    with Rosbag2McapWriter(source) as w:
        w.add_topic("/sim/js", "sensor_msgs/msg/JointState")
        for i in range(200):
            w.write_message("/sim/js", JointState(name=["j"], position=[float(i)]), t0 + i * 5_000_000)
    copy = tmp_path / "copy"
    recorder = start(node_cmd("recorder_node", "-o", str(copy), "--topics", "/sim/js", "--use-sim-time"))
    try:
        player = subprocess.run(node_cmd("player_node", str(source), "--rate", "2", "--delay", "0.3",
                                         "--wait-for-subscribers", "30", "--clock-rate", "200"),
                                capture_output=True, text=True, timeout=60)
        assert player.returncode == 0, player.stderr
        time.sleep(0.5)
        recorder.send_signal(signal.SIGINT)
        _out, err = recorder.communicate(timeout=30)
    finally:
        if recorder.poll() is None:
            recorder.kill()
    assert recorder.returncode == 0, err
    reader = BagReader(copy)
    recorded = [(m.log_time, reader.deserialize(m).position[0]) for m in reader.messages()]
    assert [p for _, p in recorded] == [float(i) for i in range(200)]
    stamps = [t for t, _ in recorded]
    assert stamps == sorted(stamps)
    # Bag time (not wall time): within the source's span plus a little clock lag.
    assert t0 <= stamps[0] and stamps[-1] <= t0 + 199 * 5_000_000 + 10**9


def test_recorder_survives_garbage_and_a_backward_clock_jump(tmp_path):
    """Garbage bytes published on a topic change nothing, a backward /clock jump is logged and counted while
    recording goes on; /diagnostics says so and the bag is complete (exit 0). (A topic with two
    types is skipped and counted too, but which the recorder sees first is a discovery race.)"""
    ros_or_skip()
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from hexo_motion.bag import BagReader

    context = rclpy.context.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("rec_odd_talker", context=context)
    diags = []
    node.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda m: diags.extend(s for s in m.status if s.name == "hexo_motion: recorder"), 10)
    clock = node.create_publisher(Clock, "/clock", QoSProfile(depth=10))
    data = node.create_publisher(String, "/rec2/data", QoSProfile(depth=100))
    garbage = node.create_publisher(JointState, "/rec2/garbage", QoSProfile(depth=100))
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)

    def spin(seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)

    def tick(t):
        c = Clock()
        c.clock.sec, c.clock.nanosec = int(t), int(round((t % 1) * 1e9))
        clock.publish(c)

    bag = tmp_path / "odd"
    rec = start(node_cmd("recorder_node", "-o", str(bag), "--regex", "/rec2/.*", "--use-sim-time",
                         "--polling-interval", "50"))
    blobs = [bytes(range(n)) for n in (0, 1, 3, 17, 64)]
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not (data.get_subscription_count() and garbage.get_subscription_count()
                                                   and clock.get_subscription_count()):
            tick(100.0)
            spin(0.05)
        assert data.get_subscription_count() and garbage.get_subscription_count()
        for i in range(20):
            tick(100.0 + 0.01 * i)
            spin(0.01)
            data.publish(String(data=f"before {i}"))
        for blob in blobs:
            garbage.publish(blob)                  # serialized bytes that are no JointState
        for i in range(20):
            tick(10.0 + 0.01 * i)                  # the clock went back 90 s (a simulator reset)
            spin(0.01)
            data.publish(String(data=f"after {i}"))
        spin(2.5)                                  # a diagnostics period after the jump
        rec.send_signal(signal.SIGINT)
        _out, err = rec.communicate(timeout=30)
    finally:
        if rec.poll() is None:
            rec.kill()
        node.destroy_node()
        rclpy.shutdown(context=context)
    assert rec.returncode == 0, err
    assert "clock jumped back" in err
    reader = BagReader(bag)
    got = [(m.topic, m.log_time, m.data) for m in reader.messages()]
    texts = [reader.deserialize(m).data for m in reader.messages() if m.topic == "/rec2/data"]
    assert texts == [f"before {i}" for i in range(20)] + [f"after {i}" for i in range(20)]
    # Serialized bytes that are no JointState: Fast DDS does not deliver them (measured: neither
    # raw nor typed subscribers receive them), so they cannot reach a node; nothing else changed.
    assert all(t in ("/rec2/data", "/rec2/garbage") for t, _, _ in got)
    after = [lt for t, lt, _ in got if t == "/rec2/data"][20:]
    assert all(lt < 11 * 10**9 for lt in after)     # stamped on the clock after the jump
    values = {kv.key: kv.value for kv in diags[-1].values}
    assert int(values["clock_jumps"]) >= 1
    assert int(values["bug"]) == 0 and int(values["written"]) == 40
