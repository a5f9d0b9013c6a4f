"""The simulated exoskeleton and the CAN bridge in ONE process, on python-can's in-process bus.

python-can's `virtual` interface only connects buses of the same process, so where no SocketCAN
vcan0 exists (this development machine's kernel has none) the simulator and the bridge share a
process and a virtual channel; everything else of the graph still runs in its own process over
DDS. With a vcan0 the demo starts `sim` and `can_bridge` as separate processes instead. The bridge
starts stopped: `python -m hexo_motion.demo.operator` (or `hexo-operator reset`) enables the drives.

    python -m hexo_motion.demo.sim_host --subject new_speed_change --duration 20 [--rate 1.0]
        [--mode zero_force] [--seed 0] [--ros-args ...]
"""
from __future__ import annotations

import argparse
import sys

import rclpy
import rclpy.executors
from rclpy.parameter import Parameter

from hexo_can_bridge.bridge_node import CanBridgeNode
from hexo_sim_node.sim_node import SimNode


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="sim_host", description=__doc__.splitlines()[0])
    ap.add_argument("--subject", default="train_1")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mode", default="zero_force", choices=["zero_force", "assist"])
    ap.add_argument("--duration", type=float, default=0.0, help="simulated seconds (0 = until stopped)")
    ap.add_argument("--rate", type=float, default=1.0, help="simulated seconds per wall second (0 = unpaced)")
    ap.add_argument("--channel", default="hexo_demo")
    ap.add_argument("--sensor-timeout", type=float, default=0.05,
                    help="the bridge's sensor interlock in this shared process (simulated s; default 0.05)")
    ap.add_argument("--watchdog-timeout", type=float, default=0.3,
                    help="the bridge's reference watchdog and max reference age (simulated s; default 0.3)")
    args, rest = ap.parse_known_args(sys.argv[1:] if argv is None else argv)
    # Several busy threads (simulator, bridge receive and transmit, executor) in one process: hand
    # the GIL over every 1 ms instead of every 5 ms, so the bridge's threads wait less for it.
    sys.setswitchinterval(0.001)
    rclpy.init(args=[sys.argv[0], *rest])
    # Always on simulated time: the simulator publishes /clock and stamps every frame with the
    # instant it describes, so a CPU hiccup delays messages but never distorts their time base
    # (the graph's nodes run with use_sim_time). The bridge keeps those frame stamps.
    bridge = CanBridgeNode(parameter_overrides=[
        Parameter("interface", value="virtual"), Parameter("channel", value=args.channel),
        # Every age check of the bridge (watchdog, stale sensors, reference age) runs on its node
        # clock, i.e. on simulated time here: no timeout is scaled by the rate by hand. The command
        # signing key comes from $HEXO_KEY_FILE (the demo sets it to its per-run key).
        Parameter("use_sim_time", value=True), Parameter("stamp_source", value="kernel"),
        # The simulator and the bridge share this Python process (and its GIL) on a 2-core machine:
        # the bridge's receive thread can lag the simulator's frames by 10-20 ms of simulated time,
        # which the real bridge's 10 ms sensor interlock would call a dead sensor. Here it is 50 ms
        # (said in the README; the real bridge keeps its default, tested in test/can and test/vcan).
        Parameter("sensor_timeout", value=args.sensor_timeout),
        # Likewise the reference path: ten Python processes on 2 cores stall the generator or this
        # executor for 100-200 ms of simulated time now and then (issue 10, real time), and every
        # safe stop is latched: the demo's graph runs with 0.3 s (real bridge default: 0.1 s).
        Parameter("watchdog_timeout", value=args.watchdog_timeout),
        Parameter("reference_max_age", value=args.watchdog_timeout)])
    sim = SimNode({"interface": "virtual", "channel": args.channel, "subject": args.subject, "seed": args.seed,
                   "mode": args.mode, "duration": args.duration, "real_time": False,
                   "rate": args.rate, "publish_clock": True,
                   # /clock at the generator's 500 Hz, not the 1 kHz tick: every node on sim time
                   # handles each /clock message, and half of them would only cost CPU.
                   "clock_rate_hz": 500.0,
                   # Ground truth is for tests and plots: 100 Hz is plenty (heel-strike times in it
                   # are exact values, not samples) and saves 400 large messages per second.
                   "gt_rate_hz": 100.0})
    # The simulated drives' own command timeout follows the same reasoning as the bridge's watchdog
    # above (a real drive's is its firmware's, 50 ms in config/sim_subjects.yaml).
    sim.sim.exo.params.command_timeout_s = max(sim.sim.exo.params.command_timeout_s, args.watchdog_timeout)
    # One executor thread: the simulator and the bridge's bus I/O run in their own threads; the
    # executor only serves the reference subscription and timers (a MultiThreadedExecutor costs
    # about half of this process's CPU in futures and wait-set bookkeeping, measured with py-spy).
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(sim)
    executor.add_node(bridge)
    try:
        while rclpy.ok() and not sim.finished.is_set():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        for node in (sim, bridge):
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return 1 if getattr(sim, "error", None) else 0


if __name__ == "__main__":
    sys.exit(main())
