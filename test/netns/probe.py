"""A listener on one "computer" of the two-computer test: writes what arrives as JSON lines.

    python probe.py --out FILE

One line per message: {"t": topic, "src": DDS source timestamp (ns, the publisher's wall clock),
"rx": reception timestamp (ns, this side's wall clock), ...fields}. Both namespaces share one
kernel clock, so rx - src is the one-way latency across the link. /hexo/reference is taken raw
(serialized, never deserialized: 500 Hz) and only timed.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys

import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from hexo_msgs.msg import AdaptationReport, ExoStatus, GaitEvent, JointCommand, JointReference, ProMPWeights


def _sec(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    args, rest = ap.parse_known_args(argv)
    rclpy.init(args=[sys.argv[0], *rest])
    node = rclpy.create_node("netns_probe")
    out = open(args.out, "w", buffering=1)

    def write(topic, info, **fields):
        out.write(json.dumps({"t": topic, "src": info["source_timestamp"], "rx": info["received_timestamp"],
                              **fields}) + "\n")

    reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(JointReference, "/hexo/reference", lambda data, info: write("/hexo/reference", info),
                             QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)
    node.create_subscription(ExoStatus, "/hexo/status", lambda m, info: write(
        "/hexo/status", info, stamp=_sec(m.header.stamp), active=m.safe_stop_active, reason=m.safe_stop_reason,
        mode=m.mode_name), latched)
    node.create_subscription(JointCommand, "/hexo/command_sent", lambda m, info: write(
        "/hexo/command_sent", info, stamp=_sec(m.header.stamp), names=list(m.joint_names),
        q=list(m.position), v=list(m.velocity), mode=m.mode), reliable)
    node.create_subscription(ProMPWeights, "/hexo/promp_weights", lambda m, info: write(
        "/hexo/promp_weights", info, leg=m.leg, version=m.version, updates=m.update_count), reliable)
    node.create_subscription(GaitEvent, "/hexo/gait_events", lambda m, info: write(
        "/hexo/gait_events", info, leg=m.leg, type=m.type, accepted=m.accepted, event=_sec(m.event_time),
        cycle=m.cycle_index), reliable)
    node.create_subscription(AdaptationReport, "/hexo/adaptation", lambda m, info: write(
        "/hexo/adaptation", info, leg=m.leg, cycle=m.cycle_index, update=m.update_index,
        before=m.total_cost_before, after=m.total_cost_after), reliable)
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        out.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
