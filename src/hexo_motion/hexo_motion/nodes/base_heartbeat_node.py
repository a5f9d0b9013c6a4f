"""`ros2 run hexo_motion base_heartbeat`: the base station's heartbeat to the exoskeleton's computer.

On the base station (docs/two_computers.md). Publishes std_msgs/Header on `topic`
(/hexo/base_heartbeat) every `period` s (0.05) on the STEADY clock, best effort (a late heartbeat
is worth nothing; a lost one is replaced 50 ms later). header.stamp = wall time, frame_id =
`station` (informative only: the receiver judges freshness by its own receive time, so the two
computers need no synchronised clocks). The generator on the exoskeleton, started with
`-p supervisor_topic:=/hexo/base_heartbeat`, publishes no reference while the heartbeat is older than
its `supervisor_timeout` (0.5 s: 10 periods, so 2 % packet loss never trips it, P = 0.02^10), and
the bridge then latches its safe stop: losing the link to the base station stops the exoskeleton,
and only a signed operator reset resumes it once the link is back.

Not authenticated: a forged heartbeat cannot move a joint, it can only keep an already-reset
exoskeleton walking on its own computer's loop, which every interlock of the bridge still guards.
"""
from __future__ import annotations

import sys
import time

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

from .ros_util import spin_node

HEARTBEAT_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)


class BaseHeartbeatNode(Node):
    def __init__(self):
        super().__init__("base_heartbeat")
        D = ParameterDescriptor
        p = {x.name: x.value for x in self.declare_parameters("", [
            ("topic", "/hexo/base_heartbeat", D(read_only=True)),
            ("period", 0.05, D(description="s between heartbeats (steady clock)", read_only=True)),
            ("station", "base_station", D(description="frame_id of the heartbeats", read_only=True)),
        ])}
        period = float(p["period"])
        if not 0.001 <= period <= 10.0:
            raise ValueError(f"parameter period must be in [0.001, 10] s, got {period}")
        self.station = str(p["station"])
        self.pub = self.create_publisher(Header, p["topic"], HEARTBEAT_QOS)
        self.sent = 0
        self.create_timer(period, self.beat, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"heartbeat on {p['topic']} every {period * 1000:.0f} ms")

    def beat(self) -> None:
        msg = Header(frame_id=self.station)
        msg.stamp.sec, ns = divmod(time.time_ns(), 1_000_000_000)
        msg.stamp.nanosec = ns
        self.pub.publish(msg)
        self.sent += 1


def main(args=None) -> int:
    return spin_node(BaseHeartbeatNode, args)


if __name__ == "__main__":
    sys.exit(main())
