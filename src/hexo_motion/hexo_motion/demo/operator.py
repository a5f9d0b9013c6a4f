"""What the operator does once the high-level controller is running: wait until references flow
on /hexo/reference, then enable the drives.

1. The CAN bridge starts stopped (safe-stop frames, reason STARTUP) and commands only after a
   SIGNED operator reset: `hexo-operator reset --confirm` (hexo_common.operator_cli, the command
   a real operator runs; key from $HEXO_KEY_FILE, which the demo sets to its per-run key).
2. The exoskeleton's ARM latched SAFE_STOP from the bridge's safe-stop frames: its own operator
   procedure (the simulator's `operator_reset` service; a real HEXO has a button) clears it, after
   the bridge stopped sending safe-stop frames.
3. /hexo/status must then show the drives enabled (safe_stop_active false, ARM in a run mode);
   otherwise the sequence is tried again (at most --attempts times).

Used by the demo and `hexo-bench graph`:

    python -m hexo_motion.demo.operator [--timeout 60] [--service /can_bridge/operator_reset]
        [--arm-service /hexo_sim/operator_reset] [--attempts 3]
"""
from __future__ import annotations

import argparse
import sys
import time

import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger
from hexo_common.topics import REFERENCE, STATUS

from hexo_msgs.msg import ExoStatus, JointReference

RUN_MODES = (1, 2)          # ExoStatus.MODE_ZERO_FORCE, MODE_ASSIST


def _say(text: str) -> None:
    print(f"[operator] {text}", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="operator", description=__doc__.splitlines()[0])
    ap.add_argument("--timeout", type=float, default=60.0, help="wall seconds to wait for references")
    ap.add_argument("--service", default="/can_bridge/operator_reset", help="the bridge's signed OperatorReset")
    ap.add_argument("--arm-service", default="/hexo_sim/operator_reset", help="the ARM's (simulator's) Trigger")
    ap.add_argument("--attempts", type=int, default=3)
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    from hexo_common import operator_cli

    rclpy.init()
    node = rclpy.create_node("hexo_demo_operator")
    seen, status = [], []
    node.create_subscription(JointReference, REFERENCE, lambda m: seen.append(m.status), 10)
    node.create_subscription(ExoStatus, STATUS, status.append,
                             QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                                        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    arm = node.create_client(Trigger, args.arm_service)
    end = time.monotonic() + args.timeout

    def spin(seconds: float) -> None:
        stop = time.monotonic() + seconds
        while time.monotonic() < stop:
            rclpy.spin_once(node, timeout_sec=0.05)

    def enabled() -> bool:
        return bool(status) and not status[-1].safe_stop_active and int(status[-1].mode) in RUN_MODES
    try:
        while time.monotonic() < end and len(seen) < 20:
            rclpy.spin_once(node, timeout_sec=0.1)
        if len(seen) < 20:
            _say(f"no references within {args.timeout:.0f} s: the drives stay stopped")
            return 1
        if not arm.wait_for_service(timeout_sec=max(1.0, end - time.monotonic())):
            _say(f"service {args.arm_service} not available: the drives stay stopped")
            return 1
        for attempt in range(1, args.attempts + 1):
            rc = operator_cli.main(["reset", "--confirm", "--service", args.service, "--timeout", "10",
                                    "--reason", f"hexo-demo operator, attempt {attempt}"])
            spin(0.3)                      # the bridge's last safe-stop frames reach the ARM first
            future = arm.call_async(Trigger.Request())
            rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
            arm_ok = future.done() and future.result() is not None and future.result().success
            deadline = time.monotonic() + 3.0
            while time.monotonic() < deadline and not enabled():
                rclpy.spin_once(node, timeout_sec=0.05)
            last = status[-1] if status else None
            state = ("no /hexo/status" if last is None else
                     f"safe_stop_active={bool(last.safe_stop_active)} reason={last.safe_stop_reason or '-'} "
                     f"mode={last.mode_name or last.mode}")
            if rc == 0 and arm_ok and enabled():
                _say(f"references flowing; bridge reset and ARM reset done (attempt {attempt}): {state}")
                return 0
            _say(f"attempt {attempt}: bridge reset exit {rc}, ARM reset {'ok' if arm_ok else 'FAILED'}, {state}")
            spin(0.5)
        _say("the drives could not be enabled: they stay stopped")
        return 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
