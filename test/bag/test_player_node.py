"""`bag_player` end to end: a bag written with known timing is played to a listener node.

Checked: every message of the known topics arrives in order and unchanged; the spacing scales
with --rate (only the ratio of spans is bounded, loosely: this machine is shared); /clock
carries the bag time; an unknown type is skipped with a warning; a truncated bag plays its
readable part then exits 2 naming the offset; a corrupt file exits 1 with a clear message.
"""
import subprocess

import pytest

from bagtest_util import Listener, node_cmd, ros_or_skip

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

    return Listener("bag_test_listener", [
        ("/play/js", JointState, QoSProfile(depth=100)),
        ("/play/status", String, QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL)),
        ("/clock", Clock, QoSProfile(depth=100)),
    ])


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
            listener.wait_for(lambda: len(listener.of("/play/js")) > 0, timeout=20)
            watch()
            _out, err = proc.communicate(timeout=60)
            listener.wait_for(lambda: len(listener.of("/play/js")) >= N_JS, timeout=5)
        finally:
            if proc.poll() is None:
                proc.kill()
            listener.close()
        # The recorded offer (transient_local) is what the player offers again.
        assert [p.qos_profile.durability.name for p in offered] == ["TRANSIENT_LOCAL"]
        assert proc.returncode == 0, err
        js = listener.of("/play/js")
        assert [m.position[0] for _, m in js] == [e[2].position[0] for e in events if e[1] == "/play/js"]
        assert [m.data for _, m in listener.of("/play/status")] == [f"s{i}" for i in range(N_ST)]
        spans[rate] = _span([t for t, _ in js])
        clock = [m.clock.sec * 10**9 + m.clock.nanosec for _, m in listener.of("/clock")]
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
    assert [m.position[0] for _, m in listener.of("/play/js")] == expected
    assert listener.of("/play/status") == []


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
        listener.wait_for(lambda: len(listener.got) >= len(readable), timeout=3)
    finally:
        listener.close()
    assert proc.returncode == 2, proc.stderr
    assert "truncated" in proc.stderr and f"at byte {info.value.offset}" in proc.stderr
    played = len(listener.of("/play/js")) + len(listener.of("/play/status"))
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
        listener.wait_for(lambda: len(listener.of("/play/js")) >= 2 * N_JS + 5, timeout=30)
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        listener.close()
    assert proc.returncode == 0, err
    positions = [m.position[0] for _, m in listener.of("/play/js")]
    one_pass = [e[2].position[0] for e in events if e[1] == "/play/js"]
    assert positions[:2 * N_JS] == one_pass + one_pass
