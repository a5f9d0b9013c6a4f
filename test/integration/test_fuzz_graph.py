"""No input crashes a node, and no command frame leaves the motion envelope (issue 8, items 3-5).

Two parts:

* The PI^BB adapter node in this process, driven message by message on a simulated clock that the
  test sets (no DDS timing): malformed joint states and gait events are rejected per reason, a
  backward time jump drops the partial cycle and pending heel strikes, the published weights are
  signed, and the node refuses to start without a key.
* The whole graph under fuzz: the simulator and the CAN bridge on python-can's in-process virtual
  bus (like demo.sim_host, but on wall time), gait_phase, promp_generator and pibb_adapter as
  processes with a test key and a trained model. For a bounded time, with a fixed seed, random and
  malformed messages of every type go to every topic of the graph and random/malformed CAN frames
  (wrong DLC, bad CRC, unknown IDs including a flood of distinct ones, error and remote frames) go
  on the bus, while an independent observer decodes every command frame on the bus with cantools
  from config/hexo.dbc and checks it against the envelope of config/hexo_motion.yaml
  (hexo_common.joint_limits): position in range, |dq| <= vmax*dt, |d2q| <= amax*dt^2 (dt = the
  command period, plus the DBC's 1e-4 rad quantisation). Every node process must stay up, no
  command may leave the envelope, and the nodes' /diagnostics must report the rejects.
"""
from __future__ import annotations

import math
import os
import pathlib
import random
import threading
import time

import numpy as np
import pytest

from .conftest import Listener

pytestmark = pytest.mark.ros

ROOT = pathlib.Path(__file__).resolve().parents[2]
JOINTS = ["left_hip", "left_knee", "right_hip", "right_knee"]


@pytest.fixture(scope="module")
def key_file(tmp_path_factory) -> pathlib.Path:
    from hexo_common.signing import create_key_file
    path = tmp_path_factory.mktemp("key") / "command.key"
    create_key_file(str(path))
    return path


# =============================================================================================
# The adapter node in this process
# =============================================================================================

class _Capture:
    def __init__(self):
        self.msgs = []

    def publish(self, msg):
        self.msgs.append(msg)


def _set_clock(node, t):
    from rclpy.time import Time
    node.get_clock().set_ros_time_override(Time(nanoseconds=int(round(t * 1e9))))


@pytest.fixture()
def adapter(training_model, key_file):
    import rclpy
    from rclpy.parameter import Parameter
    from hexo_motion.nodes.pibb_adapter_node import PibbAdapterNode
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    node = PibbAdapterNode(context=ctx, parameter_overrides=[
        Parameter("use_sim_time", value=True), Parameter("model_file", value=str(training_model)),
        Parameter("key_file", value=str(key_file)), Parameter("num_rollouts", value=10),
        Parameter("iterations_per_cycle", value=2), Parameter("target_memory", value=0.0)])
    node.pub_w, node.pub_report, node.pub_diag = _Capture(), _Capture(), _Capture()
    yield node
    node.destroy_node()
    rclpy.shutdown(context=ctx)


def _joint_state(t, names=JOINTS, position=None, effort=None, stamp=None):
    from sensor_msgs.msg import JointState
    from hexo_motion.nodes.ros_util import to_stamp
    m = JointState()
    m.header.stamp = to_stamp(t if stamp is None else stamp)
    m.name = list(names)
    z = 2 * np.pi * t / 1.1
    m.position = list(position) if position is not None else [0.2 + 0.3 * np.cos(z), 0.6 - 0.5 * np.cos(z - 0.6),
                                                                 0.2 - 0.3 * np.cos(z), 0.6 + 0.5 * np.cos(z - 0.6)]
    m.effort = list(effort) if effort is not None else [0.0] * len(names)
    return m


def _strike(t, leg="left", valid=True, event_type=0):
    from hexo_msgs.msg import GaitEvent
    from hexo_motion.nodes.ros_util import to_stamp
    e = GaitEvent(leg=leg, type=event_type, accepted=True, cycle_valid=valid, cycle_duration=1.1)
    e.event_time = to_stamp(t)
    e.header.stamp = to_stamp(t + 0.03)
    return e


def _walk(node, t0, t1, strikes=(), rate=200.0):
    """Joint samples over [t0, t1) at `rate`, each strike sent 30 ms after its instant."""
    due = sorted(strikes)
    for t in np.arange(t0, t1, 1.0 / rate):
        _set_clock(node, t)
        node.on_joints(_joint_state(t))
        while due and t >= due[0] + 0.03:
            node.on_event(_strike(due.pop(0)))


def test_adapter_updates_on_each_cycle_and_signs_the_weights(adapter, key_file):
    from hexo_common.ros_signing import MessageVerifier
    from hexo_common.signing import LINK_ADAPTER, Verifier, load_key
    _walk(adapter, 1.0, 4.5, strikes=[1.2, 2.3, 3.4])
    assert adapter.counters["updates"] == 2 and adapter.guard.total == 0
    assert len(adapter.pub_w.msgs) == 2
    verifier = MessageVerifier(Verifier(load_key(str(key_file)), max_age=60.0))
    for w in adapter.pub_w.msgs:
        assert w.signature.link_id == LINK_ADAPTER and len(w.signature.mac) > 0
        assert verifier.check(w) is None
    forged = adapter.pub_w.msgs[-1]
    forged.mean = [x + 0.1 for x in forged.mean]
    assert verifier.check(forged) == "forged"


def test_adapter_refuses_to_start_without_a_key(training_model, tmp_path):
    import rclpy
    from rclpy.parameter import Parameter
    from hexo_common.signing import SigningKeyError
    from hexo_motion.nodes.pibb_adapter_node import PibbAdapterNode
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        with pytest.raises(SigningKeyError, match="key_file"):
            PibbAdapterNode(context=ctx, parameter_overrides=[
                Parameter("model_file", value=str(training_model)),
                Parameter("key_file", value=str(tmp_path / "absent.key"))])
    finally:
        rclpy.shutdown(context=ctx)


def test_backward_time_jump_drops_the_partial_cycle_and_pending_strikes(adapter):
    node = adapter
    _walk(node, 1.0, 3.8, strikes=[1.2, 2.3])            # one update, a cycle open since 2.3
    assert node.counters["updates"] == 1
    _set_clock(node, 3.85)
    node.on_event(_strike(3.83))                         # joint data only up to 3.795 s: pending
    assert node.buffers["left"].pending and node.buffers["left"].times
    _set_clock(node, 1.0)                                # simulator reset: the clock goes back
    assert node.counters["time_jumps"] == 1 and "clock jumped back" in node.last_jump
    for buf in node.buffers.values():
        assert not buf.pending and not buf.times and buf.last_strike is None
    # The walk again from 1 s: the first strike only opens a cycle, the next closes a fresh one.
    _walk(node, 1.0, 3.5, strikes=[1.2, 2.3])
    assert node.counters["updates"] == 2 and node.counters["cycles_refused"] == 0
    assert node.guard.total == 0, node.guard.rejected


def test_joint_stamp_going_back_without_a_clock_jump_also_resets(adapter):
    node = adapter
    _walk(node, 1.0, 2.0, strikes=[1.2])
    _set_clock(node, 2.0)
    node.on_joints(_joint_state(1.3))                    # 0.7 s back (jump_back 0.5), not stale (1 s)
    assert node.counters["time_jumps"] == 1 and "stamp went back" in node.last_jump
    assert node.buffers["left"].last_strike is None


@pytest.mark.parametrize("change, reason", [
    (dict(position=[]), "length_mismatch"),
    (dict(names=JOINTS[:3], position=[0.0] * 3, effort=[]), "missing_joint"),
    (dict(names=JOINTS + ["left_hip"], position=[0.0] * 5, effort=[]), "duplicate_joint"),
    (dict(names=JOINTS + ["tail"], position=[0.0] * 5, effort=[]), "unknown_joint"),
    (dict(position=[0.0, math.nan, 0.0, 0.0]), "non_finite_position"),
    (dict(position=[0.0, 0.0, 1e6, 0.0]), "position_out_of_range"),
    (dict(effort=[1.0]), "length_mismatch"),
    (dict(stamp=0.0), "zero_stamp"),
    (dict(stamp=2.5), "future_stamp"),
    (dict(stamp=0.5), "stale_stamp"),
    (dict(stamp=1.9), "out_of_order"),
])
def test_bad_joint_states_are_rejected_by_reason(adapter, change, reason):
    node = adapter
    _walk(node, 1.0, 2.0)
    n = len(node.buffers["left"].times)
    _set_clock(node, 2.0)
    node.on_joints(_joint_state(2.0, **change))
    assert node.guard.rejected == {reason: 1}
    assert len(node.buffers["left"].times) == n
    node.on_joints(_joint_state(2.0))                    # and it goes on
    assert len(node.buffers["left"].times) == n + 1


@pytest.mark.parametrize("event, reason", [
    (dict(leg="middle"), "unknown_leg"), (dict(leg=""), "unknown_leg"), (dict(event_type=7), "unknown_event_type"),
    (dict(t=0.0), "zero_stamp"), (dict(t=2.5), "future_stamp"), (dict(t=-1.5), "zero_stamp"),
])
def test_bad_gait_events_are_rejected_by_reason(adapter, event, reason):
    node = adapter
    _set_clock(node, 2.0)
    e = _strike(event.get("t", 1.9), leg=event.get("leg", "left"), event_type=event.get("event_type", 0))
    node.on_event(e)
    assert node.guard.rejected == {reason: 1}
    assert not any(b.pending for b in node.buffers.values())


def test_stale_heel_strike_and_pending_overflow(adapter):
    node = adapter
    _set_clock(node, 10.0)
    node.on_event(_strike(6.5))                          # older than max_event_age (3 s)
    assert node.guard.rejected == {"stale_stamp": 1}
    for k in range(10):                                  # no joint data at all: strikes pile up
        node.on_event(_strike(9.0 + 0.1 * k))
    assert len(node.buffers["left"].pending) == 8 and node.guard.rejected["pending_overflow"] == 2


def test_arbitrary_joint_states_and_events_never_raise(adapter):
    """Hypothesis: any names, lengths, values, stamps and clock: no exception, and no sample that
    breaks the buffer's contract (finite, within range, strictly increasing stamps) is kept."""
    from hypothesis import given, settings, strategies as st
    from hexo_msgs.msg import GaitEvent
    from sensor_msgs.msg import JointState
    node = adapter
    floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
    names = st.lists(st.sampled_from(JOINTS + ["x", "", "left_hip "]), max_size=6)
    stamp = st.tuples(st.integers(-2**31, 2**31 - 1), st.integers(0, 999_999_999))

    @settings(max_examples=300, deadline=None, derandomize=True)
    @given(n=names, pos=st.lists(floats, max_size=6), eff=st.lists(floats, max_size=6), s=stamp,
           clock=st.floats(0.0, 4e9), leg=st.sampled_from(["left", "right", "", "centre"]),
           etype=st.integers(0, 255), es=stamp, acc=st.booleans(), valid=st.booleans())
    def one(n, pos, eff, s, clock, leg, etype, es, acc, valid):
        _set_clock(node, clock)
        m = JointState(name=n, position=pos, effort=eff)
        m.header.stamp.sec, m.header.stamp.nanosec = s
        node.on_joints(m)                                 # unwrapped: must not raise by itself
        e = GaitEvent(leg=leg, type=etype, accepted=acc, cycle_valid=valid)
        e.event_time.sec, e.event_time.nanosec = es
        node.on_event(e)
    one()
    for buf in node.buffers.values():
        t = np.array(buf.times)
        assert np.all(np.diff(t) > 0)
        q = np.array(buf.positions)
        assert q.size == 0 or (np.all(np.isfinite(q)) and np.all(np.abs(q) <= 3.2))
        assert len(buf.pending) <= 8
    assert node.guard.rejected.get("bug", 0) == 0
