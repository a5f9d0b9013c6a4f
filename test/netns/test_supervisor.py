"""The base station's heartbeat and the generator's supervisor (one machine, shared memory DDS).

promp_generator with supervisor_topic publishes no reference before the first heartbeat, publishes
while heartbeats arrive, stops within supervisor_timeout once they stop (that is what makes the
bridge's watchdog latch its safe stop when the link to the base station is cut) and publishes
again when they come back. base_heartbeat publishes at its period with its station name.
"""
from __future__ import annotations

import os
import time

import pytest

pytest.importorskip("rclpy")
pytestmark = pytest.mark.ros

from support.listener import Listener  # noqa: E402

TIMEOUT = 0.3


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    from hexo_common.signing import create_key_file

    from hexo_motion.demo.processes import ros_env
    key = tmp_path_factory.mktemp("key") / "command.key"
    create_key_file(str(key))
    return ros_env(domain_id=int(os.environ["ROS_DOMAIN_ID"]), extra={"HEXO_KEY_FILE": str(key)})


def test_no_heartbeat_no_reference(env, tmp_path):
    from support.live_model import training_model_file
    from hexo_msgs.msg import GaitPhase, JointReference
    from std_msgs.msg import Header

    from hexo_motion.demo.processes import NodeProcess
    from hexo_common.timeconv import to_stamp

    model = training_model_file(tmp_path, seconds=8.0)
    proc = NodeProcess.node("hexo_motion", "promp_generator", tmp_path, env, params={
        "model_file": str(model), "supervisor_topic": "/hexo/test_heartbeat", "supervisor_timeout": TIMEOUT})
    listener = Listener({"/hexo/reference": (JointReference, 100)}, name="supervisor_test")
    from rclpy.qos import qos_profile_sensor_data
    phase_pub = listener.node.create_publisher(GaitPhase, "/hexo/gait_phase", 50)
    beat_pub = listener.node.create_publisher(Header, "/hexo/test_heartbeat", qos_profile_sensor_data)
    clock = listener.node.get_clock()
    beats = []

    def run(seconds, beating):
        end = time.monotonic() + seconds
        next_beat = 0.0
        while time.monotonic() < end:
            t = clock.now().nanoseconds * 1e-9
            for leg, z0 in (("left", 0.0), ("right", 0.5)):
                m = GaitPhase(leg=leg, phase=(z0 + t) % 1.0, phase_rate=1.0, cycle_duration=1.0, valid=True)
                m.header.stamp = to_stamp(t)
                phase_pub.publish(m)
            if beating and time.monotonic() >= next_beat:
                beat_pub.publish(Header(frame_id="test"))
                beats.append(time.monotonic())
                next_beat = time.monotonic() + 0.05
            time.sleep(0.005)

    def refs_between(a, b):
        return [t for t, _ in listener.get("/hexo/reference") if a <= t < b]

    try:
        # the node is up and gets phases, but no heartbeat: nothing
        t0 = time.monotonic()
        run(4.0, beating=False)
        assert proc.alive(), proc.log_tail()
        assert listener.get("/hexo/reference") == [], "references without any heartbeat"
        # heartbeats: references
        t1 = time.monotonic()
        run(2.0, beating=True)
        assert len(refs_between(t1, time.monotonic())) > 200, proc.log_tail()
        # heartbeats stop: references stop within the timeout (+ delivery and scheduling)
        last_beat = beats[-1]
        t2 = time.monotonic()
        run(1.5, beating=False)
        after = refs_between(t2, time.monotonic())
        assert after, "the references stopped before the timeout"
        # not before the timeout after the last heartbeat; the upper bound leaves room for a loaded
        # machine delivering the last references late to this listener
        assert after[-1] - last_beat >= TIMEOUT - 0.05, after[-1] - last_beat
        assert after[-1] - last_beat <= TIMEOUT + 1.0, after[-1] - last_beat
        run(1.0, beating=False)
        quiet_from = time.monotonic()
        run(1.0, beating=False)
        assert refs_between(quiet_from, time.monotonic()) == []
        # heartbeats again: references again
        t3 = time.monotonic()
        run(1.0, beating=True)
        assert len(refs_between(t3, time.monotonic())) > 50
        assert "no heartbeat from the base station" in proc.log_path.read_text()
        del t0
    finally:
        listener.close()
        rc = proc.stop()
    assert rc == 0, proc.log_tail()


def test_base_heartbeat_publishes_at_its_period(env, tmp_path):
    from rclpy.qos import qos_profile_sensor_data
    from std_msgs.msg import Header

    from hexo_motion.demo.processes import NodeProcess

    proc = NodeProcess.node("hexo_motion", "base_heartbeat", tmp_path, env,
                            params={"period": 0.05, "station": "base_a", "topic": "/hexo/test_beat"})
    listener = Listener({"/hexo/test_beat": (Header, qos_profile_sensor_data)}, name="beat_test")
    try:
        assert listener.wait_for(lambda: listener.get("/hexo/test_beat"), 20), proc.log_tail()
        start = len(listener.get("/hexo/test_beat"))
        time.sleep(2.0)
        got = listener.get("/hexo/test_beat")[start:]
        assert 20 <= len(got) <= 60, len(got)             # 40 expected at 50 ms
        assert {m.frame_id for _, m in got} == {"base_a"}
        stamps = [m.stamp.sec + m.stamp.nanosec * 1e-9 for _, m in got]
        assert all(abs(s - time.time()) < 10 for s in stamps) and stamps == sorted(stamps)
    finally:
        listener.close()
        rc = proc.stop()
    assert rc == 0, proc.log_tail()
    bad = NodeProcess.node("hexo_motion", "base_heartbeat", tmp_path, env, params={"period": 0.0}, name="bad_beat")
    assert bad.wait(30) == 2
    assert "parameter period" in (text := bad.log_path.read_text()) and "out of range" in text, text
