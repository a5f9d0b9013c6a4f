"""The can_bridge node over DDS (in-process, so it can share python-can's virtual bus with the test)."""
import threading
import time

import can
import pytest

rclpy = pytest.importorskip("rclpy")
hexo_msgs = pytest.importorskip("hexo_msgs.msg", reason="hexo_msgs not built (make build)")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from hexo_can_bridge.bridge_node import CanBridgeNode  # noqa: E402

pytestmark = pytest.mark.ros

JOINTS = {"left_hip": (0.42, -1.1, 5.0), "left_knee": (1.2, 2.0, -7.5),
          "right_hip": (-0.3, 0.4, 1.25), "right_knee": (0.1, -0.2, 0.0)}


def _wait(pred, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return False


@pytest.fixture
def ros(channel, proto):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    bridge = CanBridgeNode(context=ctx, parameter_overrides=[
        Parameter("interface", value="virtual"), Parameter("channel", value=channel),
        Parameter("watchdog_timeout", value=0.1)])
    probe = rclpy.create_node("can_bridge_probe", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(bridge)
    ex.add_node(probe)
    th = threading.Thread(target=ex.spin, daemon=True)
    th.start()
    yield bridge, probe
    bridge.close()
    ex.shutdown()
    bridge.destroy_node()
    probe.destroy_node()
    rclpy.shutdown(context=ctx)
    th.join(timeout=2)


def test_joint_state_and_diagnostics_on_topics_and_reference_to_command_frames(ros, peer, proto):
    bridge, probe = ros
    states, diags = [], []
    probe.create_subscription(JointState, "/hexo/joint_states", states.append, qos_profile_sensor_data)
    probe.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    ref_pub = probe.create_publisher(hexo_msgs.JointReference, "/hexo/reference", 10)
    assert _wait(lambda: bridge.count_subscribers("/hexo/joint_states") >= 1 and
                 bridge.count_publishers("/hexo/reference") >= 1)

    def send_cycle():
        for name, (p, v, e) in JOINTS.items():
            for fid, data in proto.encode_joint_sensors(name, p, v, e):
                peer.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))

    assert _wait(lambda: (send_cycle(), len(states) > 0)[1])  # best effort: repeat until one arrives
    js = states[-1]
    assert list(js.name) == list(JOINTS)
    for i, (p, v, e) in enumerate(JOINTS.values()):
        assert js.position[i] == pytest.approx(p, abs=0.5e-4)
        assert js.velocity[i] == pytest.approx(v, abs=0.5e-3)
        assert js.effort[i] == pytest.approx(e, abs=0.5e-2)
    assert _wait(lambda: any(s.name == "hexo_can_bridge: bus" for d in diags for s in d.status))
    # the joint frames stopped: diagnostics report them stale (published on the change)
    def stale_reported():
        return any(s.name == "hexo_can_bridge: frame JOINT_ENC_LH" and s.level == b"\x03" and s.message == "stale"
                   for d in diags for s in d.status)
    assert _wait(stale_reported)

    # status frame -> ExoStatus (reliable, transient local)
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    statuses = []
    probe.create_subscription(hexo_msgs.ExoStatus, "/hexo/status", statuses.append,
                              QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                         durability=DurabilityPolicy.TRANSIENT_LOCAL))
    vals = dict(mode=2, enabled_lh=1, enabled_lk=1, enabled_rh=1, enabled_rk=1, fault_lh=0, fault_lk=1,
                fault_rh=0, fault_rk=0, battery_voltage=48.25, temperature=41, command_timeouts=0)
    peer.send(can.Message(arbitration_id=proto.frame_id("EXO_STATUS"), data=proto.encode("EXO_STATUS", vals),
                          is_extended_id=False))
    assert _wait(lambda: len(statuses) > 0)
    st = statuses[-1]
    assert st.mode == hexo_msgs.ExoStatus.MODE_ASSIST and st.mode_name == "ASSIST"
    assert list(st.joint_fault) == [False, True, False, False] and st.battery_voltage == pytest.approx(48.25)

    # reference -> command frames on the bus
    ref = hexo_msgs.JointReference(joint_names=list(JOINTS), position=[0.1, 0.2, 0.3, 0.4],
                                   velocity=[0.0] * 4, position_sigma=[], status=0)
    ref_pub.publish(ref)
    got = {}

    def read():
        m = peer.recv(0.01)
        if m is not None and proto.spec_by_id(m.arbitration_id):
            got[proto.spec_by_id(m.arbitration_id).name] = proto.decode_message(m)
        return "HLC_CMD_RK" in got and "HLC_CMD_LH" in got

    assert _wait(read)
    assert got["HLC_CMD_LH"].values["ref_position"] == pytest.approx(0.1)
    assert got["HLC_CMD_RK"].values["ref_position"] == pytest.approx(0.4)
    # references stop -> safe stop on the bus
    assert _wait(lambda: read() and "HLC_SAFE_STOP" in got, timeout=3.0)
    reason = got["HLC_SAFE_STOP"].values["reason"]
    assert proto.choice_name("HLC_SAFE_STOP", "reason", reason) == "REFERENCE_TIMEOUT"
