"""What the operator does at the ARM panel once the high-level controller is running: wait until
references flow on /hexo/reference, then clear the exoskeleton's latched SAFE_STOP (the bridge's
watchdog sends a safe stop while no reference exists yet, as it must) with the simulator's
`operator_reset` service. Used by the demo; a real HEXO has a button for this.

    python -m hexo_motion.demo.operator [--timeout 60] [--service /hexo_sim/operator_reset]
"""
from __future__ import annotations

import argparse
import sys
import time

import rclpy
from std_srvs.srv import Trigger

from hexo_msgs.msg import JointReference


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="operator", description=__doc__.splitlines()[0])
    ap.add_argument("--timeout", type=float, default=60.0, help="wall seconds to wait for references")
    ap.add_argument("--service", default="/hexo_sim/operator_reset")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    rclpy.init()
    node = rclpy.create_node("hexo_operator")
    seen = []
    node.create_subscription(JointReference, "/hexo/reference", lambda m: seen.append(m.status), 10)
    client = node.create_client(Trigger, args.service)
    end = time.monotonic() + args.timeout
    try:
        while time.monotonic() < end and len(seen) < 20:
            rclpy.spin_once(node, timeout_sec=0.1)
        if len(seen) < 20:
            print(f"[operator] no references within {args.timeout:.0f} s: exoskeleton left in safe stop", flush=True)
            return 1
        if not client.wait_for_service(timeout_sec=max(1.0, end - time.monotonic())):
            print(f"[operator] service {args.service} not available", flush=True)
            return 1
        future = client.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
        ok = future.done() and future.result().success
        print(f"[operator] references flowing; operator reset: {future.result().message if ok else 'FAILED'}",
              flush=True)
        return 0 if ok else 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
