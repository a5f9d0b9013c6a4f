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

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Header

from hexo_common import qos
from hexo_common.node_main import run_node
from hexo_common.parameters import Param
from hexo_common.ros_parameters import declare_parameters
from hexo_common.timeconv import ns_to_stamp
from hexo_common.topics import BASE_HEARTBEAT

PARAMS = [
    Param("topic", BASE_HEARTBEAT, "std_msgs/Header out"),
    Param("period", 0.05, "time between heartbeats (steady clock)", unit="s", low=0.001, high=10.0),
    Param("station", "base_station", "frame_id of the heartbeats"),
]


class BaseHeartbeatNode(Node):
    def __init__(self):
        super().__init__("base_heartbeat")
        p = declare_parameters(self, PARAMS).values
        period = p["period"]
        self.station = str(p["station"])
        self.pub = self.create_publisher(Header, p["topic"], qos.HEARTBEAT)
        self.sent = 0
        self.create_timer(period, self.beat, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"heartbeat on {p['topic']} every {period * 1000:.0f} ms")

    def beat(self) -> None:
        msg = Header(frame_id=self.station, stamp=ns_to_stamp(time.time_ns()))
        self.pub.publish(msg)
        self.sent += 1


def main(args=None) -> int:
    return run_node(BaseHeartbeatNode, args, name="base_heartbeat")


if __name__ == "__main__":
    sys.exit(main())
