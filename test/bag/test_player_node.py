"""`bag_player` end to end: a bag written with known timing is played to a listener node.

Checked: every message of the known topics arrives in order and unchanged; the spacing scales
with --rate (only the ratio of spans is bounded, loosely: this machine is shared); /clock
carries the bag time; an unknown type is skipped with a warning; a truncated bag plays its
readable part then exits 2 naming the offset; a corrupt file exits 1 with a clear message.
Command topics (/hexo/reference, /hexo/promp_weights, /hexo/command_sent and any JointReference /
ProMPWeights / JointCommand topic) are left out by default and said so; naming one in --topics
without --include-command-topics is refused; with the flag they are played with a note, and a
receiver's signature check rejects every played reference by its old timestamp.
"""
import subprocess

import pytest

from support.bags import node_cmd, ros_or_skip
from support.listener import Listener

pytestmark = pytest.mark.ros

T0 = 1_600_000_000_000_000_000
N_JS, JS_STEP = 51, 20_000_000         # 50 Hz for 1 s
N_ST, ST_STEP = 5, 250_000_000         # 4 Hz


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    ros_or_skip()
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from hexo_motion.bag import Rosbag2McapWriter
    from hexo_motion.bag.qos import qos_dict

    path = tmp_path_factory.mktemp("play") / "walk"
    events = []
    for i in range(N_JS):
        m = JointState(name=["left_hip"], position=[i * 0.01])
        events.append((T0 + i * JS_STEP, "/play/js", m))
    for i in range(N_ST):
        events.append((T0 + i * ST_STEP + 1, "/play/status", String(data=f"s{i}")))
    events.sort(key=lambda e: e[0])
    with Rosbag2McapWriter(path, chunk_size=1024) as w:
        w.add_topic("/play/js", "sensor_msgs/msg/JointState", offered_qos=[qos_dict(depth=10)])
        w.add_topic("/play/status", "std_msgs/msg/String",
                    offered_qos=[qos_dict(depth=1, durability="transient_local")])
        w.add_topic("/play/ghost", "ghost_msgs/msg/Ghost")
        for t, topic, m in events:
            w.write_message(topic, m, t)
            if topic == "/play/status":
                w.write("/play/ghost", b"\x00\x01\x00\x00\x07\x00\x00\x00", t)
    return path, events


def _listen():
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    return Listener({
        "/play/js": (JointState, QoSProfile(depth=100)),
        "/play/status": (String, QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL)),
        "/clock": (Clock, QoSProfile(depth=100)),
    }, name="bag_test_listener")


WAIT = ("--delay", "0.3", "--wait-for-subscribers", "30")  # start once the listener matched


def _play(path, *args, timeout=60):
    return subprocess.run(node_cmd("player_node", str(path), *WAIT, *args),
                          capture_output=True, text=True, timeout=timeout)


def _span(stamps):
    return stamps[-1] - stamps[0]


def test_plays_everything_in_order_with_timing_scaled_by_rate_and_clock(bag):
    path, events = bag
    spans = {}
    for rate in ("1", "10"):
        listener = _listen()
        offered = []

        def watch():
            offered.extend(listener.node.get_publishers_info_by_topic("/play/status"))

        try:
            proc = subprocess.Popen(node_cmd("player_node", str(path), *WAIT, "--rate", rate),
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            listener.wait_for(lambda: len(listener.get("/play/js")) > 0, timeout=20)
            watch()
            _out, err = proc.communicate(timeout=60)
            listener.wait_for(lambda: len(listener.get("/play/js")) >= N_JS, timeout=5)
        finally:
            if proc.poll() is None:
                proc.kill()
            listener.close()
        # The recorded offer (transient_local) is what the player offers again.
        assert [p.qos_profile.durability.name for p in offered] == ["TRANSIENT_LOCAL"]
        assert proc.returncode == 0, err
        js = listener.get("/play/js")
        assert [m.position[0] for _, m in js] == [e[2].position[0] for e in events if e[1] == "/play/js"]
        assert [m.data for _, m in listener.get("/play/status")] == [f"s{i}" for i in range(N_ST)]
        spans[rate] = _span([t for t, _ in js])
        clock = [m.clock.sec * 10**9 + m.clock.nanosec for _, m in listener.get("/clock")]
        assert len(clock) >= 5
        assert clock == sorted(clock)
        assert T0 <= clock[0] and clock[-1] <= T0 + (N_JS - 1) * JS_STEP + 10**9
        assert "skipping /play/ghost" in err and "ghost_msgs/msg/Ghost" in err
    print(f"played 1.0 s of bag: wall span {spans['1']:.3f} s at rate 1, {spans['10']:.3f} s at rate 10")
    # Bag span 1.0 s: rate 1 must take most of a second and rate 10 a fraction of it (loose).
    assert 0.5 < spans["1"] / 1.0 < 2.0
    assert 3.0 < spans["1"] / spans["10"] < 30.0


def test_start_offset_and_topic_filter(bag):
    path, events = bag
    listener = _listen()
    try:
        proc = _play(path, "--rate", "5", "--start-offset", "0.5", "--topics", "/play/js")
    finally:
        listener.close()
    assert proc.returncode == 0, proc.stderr
    expected = [e[2].position[0] for e in events if e[1] == "/play/js" and e[0] >= T0 + 500_000_000]
    assert [m.position[0] for _, m in listener.get("/play/js")] == expected
    assert listener.get("/play/status") == []


def test_truncated_bag_plays_the_readable_part_then_exits_2_with_the_offset(bag, tmp_path):
    from hexo_motion.bag import BagReadError, BagReader

    path, _ = bag
    data = (path / "walk_0.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    readable = []
    with pytest.raises(BagReadError) as info:
        for m in BagReader(cut).messages(topics=["/play/js", "/play/status"]):
            readable.append(m)
    assert readable, "the cut must leave some complete chunks"
    listener = _listen()
    try:
        proc = _play(cut, "--rate", "10")
        listener.wait_for(lambda: listener.count() >= len(readable), timeout=3)
    finally:
        listener.close()
    assert proc.returncode == 2, proc.stderr
    assert "truncated" in proc.stderr and f"at byte {info.value.offset}" in proc.stderr
    played = len(listener.get("/play/js")) + len(listener.get("/play/status"))
    assert played == len(readable)


def test_corrupt_file_is_a_clear_error_with_exit_1(tmp_path):
    ros_or_skip()
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(bytes(range(256)) * 4)
    proc = subprocess.run(node_cmd("player_node", str(junk)), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    assert "cannot read bag" in proc.stderr and "MCAP magic" in proc.stderr
    missing = subprocess.run(node_cmd("player_node", str(tmp_path / "none")), capture_output=True,
                             text=True, timeout=60)
    assert missing.returncode == 1 and "not_found" in missing.stderr


def test_loop_repeats_the_bag_until_interrupted(bag):
    import signal

    path, events = bag
    listener = _listen()
    try:
        proc = subprocess.Popen(node_cmd("player_node", str(path), "--rate", "10", "--loop",
                                         *WAIT, "--topics", "/play/js"),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        listener.wait_for(lambda: len(listener.get("/play/js")) >= 2 * N_JS + 5, timeout=30)
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        listener.close()
    assert proc.returncode == 0, err
    positions = [m.position[0] for _, m in listener.get("/play/js")]
    one_pass = [e[2].position[0] for e in events if e[1] == "/play/js"]
    assert positions[:2 * N_JS] == one_pass + one_pass


# ---- command topics -------------------------------------------------------------------------

KEY = bytes(range(40, 72))
N_CMD = 10


@pytest.fixture(scope="module")
def command_bag(tmp_path_factory):
    """A bag with signed references (signed at recording time T0), weights, a renamed reference topic."""
    ros_or_skip()
    from sensor_msgs.msg import JointState

    from hexo_msgs.msg import JointCommand, JointReference, ProMPWeights

    from hexo_common.ros_signing import sign_message
    from hexo_common.signing import LINK_ADAPTER, LINK_GENERATOR, Signer
    from hexo_motion.bag import Rosbag2McapWriter

    t_bag = [T0 / 1e9]
    ref_signer = Signer(KEY, LINK_GENERATOR, clock=lambda: t_bag[0])
    w_signer = Signer(KEY, LINK_ADAPTER, clock=lambda: t_bag[0])
    path = tmp_path_factory.mktemp("play_cmd") / "walk"
    with Rosbag2McapWriter(path) as w:
        w.add_topic("/play/js", "sensor_msgs/msg/JointState")
        w.add_topic("/hexo/reference", "hexo_msgs/msg/JointReference")
        w.add_topic("/hexo/promp_weights", "hexo_msgs/msg/ProMPWeights")
        w.add_topic("/hexo/command_sent", "hexo_msgs/msg/JointCommand")
        w.add_topic("/play/ref2", "hexo_msgs/msg/JointReference")
        for i in range(N_CMD):
            t = T0 + i * 10_000_000
            t_bag[0] = t / 1e9
            w.write_message("/play/js", JointState(name=["left_hip"], position=[i * 0.1]), t)
            ref = sign_message(ref_signer, JointReference(joint_names=["left_hip"], position=[i * 0.01],
                                                          velocity=[0.0]))
            w.write_message("/hexo/reference", ref, t + 1)
            w.write_message("/play/ref2", ref, t + 2)
            w.write_message("/hexo/command_sent", JointCommand(), t + 3)
            if i == 0:
                w.write_message("/hexo/promp_weights", sign_message(w_signer, ProMPWeights(num_basis=1)), t + 4)
    return path


def _cmd_listener():
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    from hexo_msgs.msg import JointCommand, JointReference, ProMPWeights

    return Listener({
        "/play/js": (JointState, QoSProfile(depth=100)),
        "/hexo/reference": (JointReference, QoSProfile(depth=100)),
        "/play/ref2": (JointReference, QoSProfile(depth=100)),
        "/hexo/promp_weights": (ProMPWeights, QoSProfile(depth=100)),
        "/hexo/command_sent": (JointCommand, QoSProfile(depth=100)),
    }, name="bag_cmd_listener")


def test_select_topics_rules():
    from hexo_motion.nodes.player_node import TopicSelectionError, build_parser, select_topics

    topics = {"/play/js": "sensor_msgs/msg/JointState", "/hexo/reference": "hexo_msgs/msg/JointReference",
              "/hexo/promp_weights": "hexo_msgs/msg/ProMPWeights", "/hexo/command_sent": "hexo_msgs/msg/JointCommand",
              "/play/ref2": "hexo_msgs/msg/JointReference", "/hexo/status": "hexo_msgs/msg/ExoStatus"}

    def sel(*argv):
        return select_topics(topics, build_parser().parse_args(["bag", *argv]))

    chosen, left = sel()
    assert chosen == ["/hexo/status", "/play/js"]
    assert sorted(left) == ["/hexo/command_sent", "/hexo/promp_weights", "/hexo/reference", "/play/ref2"]
    assert all("--include-command-topics" in why for why in left.values())
    assert sel("--include-command-topics")[0] == sorted(topics) and sel("--include-command-topics")[1] == {}
    assert sel("-e", "/play/.*") == (["/play/js"], {"/play/ref2": left["/play/ref2"]})
    assert sel("-x", "/hexo/.*")[0] == ["/play/js"]
    assert sel("--include-command-topics", "-x", "/play/.*")[0] == [
        "/hexo/command_sent", "/hexo/promp_weights", "/hexo/reference", "/hexo/status"]
    assert sel("--topics", "/play/js", "/hexo/status")[0] == ["/hexo/status", "/play/js"]
    assert sel("--topics", "/play/ref2", "--include-command-topics")[0] == ["/play/ref2"]
    for named in ("/hexo/reference", "/play/ref2", "/hexo/command_sent"):
        with pytest.raises(TopicSelectionError, match="--include-command-topics"):
            sel("--topics", "/play/js", named)
    with pytest.raises(TopicSelectionError):   # by name, even when this bag lacks it
        select_topics({"/play/js": "sensor_msgs/msg/JointState"},
                      build_parser().parse_args(["bag", "--topics", "/hexo/promp_weights"]))


def test_command_topics_are_left_out_by_default_and_said_so(command_bag):
    listener = _cmd_listener()
    try:
        proc = _play(command_bag, "--rate", "5")
        listener.wait_for(lambda: len(listener.get("/play/js")) >= N_CMD, timeout=5)
    finally:
        listener.close()
    assert proc.returncode == 0, proc.stderr
    assert len(listener.get("/play/js")) == N_CMD
    for topic in ("/hexo/reference", "/play/ref2", "/hexo/promp_weights", "/hexo/command_sent"):
        assert listener.get(topic) == [], topic
        assert f"{topic}: command topic" in proc.stderr
    assert "left out" in proc.stderr and "--include-command-topics" in proc.stderr
    assert "'/hexo/reference'" not in proc.stdout.split("published per topic:")[-1]


def test_naming_a_command_topic_without_the_flag_is_refused(command_bag):
    proc = subprocess.run(node_cmd("player_node", str(command_bag), "--topics", "/play/js", "/hexo/reference"),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    assert "command topic" in proc.stderr and "--include-command-topics" in proc.stderr
    assert "playing" not in proc.stdout


def test_included_command_topics_play_and_receivers_reject_them_by_timestamp(command_bag):
    from hexo_common.ros_signing import MessageVerifier
    from hexo_common.signing import Verifier

    listener = _cmd_listener()
    try:
        proc = _play(command_bag, "--rate", "5", "--include-command-topics", "-x", "/play/js")
        listener.wait_for(lambda: len(listener.get("/hexo/reference")) >= N_CMD, timeout=5)
    finally:
        listener.close()
    assert proc.returncode == 0, proc.stderr
    assert "NOTE: playing command topics" in proc.stderr and "old signature timestamp" in proc.stderr
    assert listener.get("/play/js") == []                         # --exclude still applies
    refs = [m for _, m in listener.get("/hexo/reference")]
    assert [m.position[0] for m in refs] == [i * 0.01 for i in range(N_CMD)]
    assert len(listener.get("/hexo/promp_weights")) == 1 and len(listener.get("/hexo/command_sent")) == N_CMD
    # What a receiver does with them: the signatures are genuine, but years old.
    v = MessageVerifier(Verifier(KEY))
    reasons = [v.check(m) for m in refs + [m for _, m in listener.get("/play/ref2")]
               + [m for _, m in listener.get("/hexo/promp_weights")]]
    assert reasons == ["stale_signature"] * (2 * N_CMD + 1)
    assert v.accepted == 0
