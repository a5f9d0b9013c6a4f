"""`hexo-bench graph`: timing of the live graph (issue 4 benchmarks), printed, never asserted.

1. Reference period jitter at 500 Hz: the ProMP generator on the wall clock, fed a synthetic
   400 Hz phase for both legs; the deviation of consecutive reference stamps (generator side) and
   arrival times (a subscriber in this process) from the 2 ms period, p50/p99.
2. Heel strike -> new weights live: the closed loop (simulator + bridge, gait phase, generator,
   adapter) on simulated time; for every accepted heel strike the delay until the adapter's new
   weights for that leg reach a subscriber (the generator adopts weights that arrive within the
   first 15 % of a cycle at once), in simulated ms (= wall ms at --rate 1).
(Recorder throughput: `hexo-bag-bench`.)

Every node signs or verifies commands with a key of this run (a temp dir, mode 0600, exported as
$HEXO_KEY_FILE). The closed loop is only a result when it ran under control: the operator step
(demo.operator) enables the drives once references flow, and the run's safe stops, interlock
trips, operator resets, held and envelope-limited samples and the worst commanded rates are counted
(demo.control, from /hexo/status, /hexo/reference and /hexo/command_sent). A run with a safe stop
prints "this run safe-stopped (...)" instead of its heel strike -> weights numbers.
"""
from __future__ import annotations

import json
import os
import random
import tempfile
import threading
import time

import numpy as np
from hexo_common.timeconv import seconds_to_sec_nanosec, to_sec
from hexo_common.topics import COMMAND_SENT, GAIT_EVENTS, GAIT_PHASE, PROMP_WEIGHTS, REFERENCE, STATUS


def _quantiles(x) -> dict:
    x = np.asarray(x, float)
    if x.size == 0:
        return {"n": 0}
    return {"n": int(x.size), "p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)),
            "max": float(x.max())}


class _Listener:
    def __init__(self, topics, context):
        import rclpy
        import rclpy.executors
        from rclpy.qos import qos_profile_sensor_data
        self.node = rclpy.create_node("hexo_bench_listener", context=context)
        self.data = {t: [] for t in topics}
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        status_qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)
        for topic, (cls, reliable) in topics.items():
            qos = status_qos if reliable == "status" else 100 if reliable else qos_profile_sensor_data
            self.node.create_subscription(cls, topic, lambda m, t=topic: self.data[t].append((time.monotonic(), m)),
                                          qos)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.running = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while self.running:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self):
        self.running = False
        self.thread.join(2)
        self.node.destroy_node()


def _model(path: str) -> None:
    from ..core import promp_io
    from ..core.promp import ProMP
    z = np.arange(100) / 100
    rng = np.random.default_rng(0)
    demos = []
    for _ in range(10):
        a = 1 + 0.1 * rng.standard_normal()
        hip, knee = 0.2 + 0.3 * a * np.cos(2 * np.pi * z), 0.5 - 0.45 * a * np.cos(2 * np.pi * (z - 0.1))
        demos.append(np.column_stack([hip, knee, hip, knee]))
    promp_io.save(ProMP.fit(demos, ["left_hip", "left_knee", "right_hip", "right_knee"]), path)


def run(seconds: float = 10.0, rate: float = 1.0) -> dict:
    import rclpy
    from rclpy.qos import qos_profile_sensor_data

    from hexo_msgs.msg import ExoStatus, GaitEvent, GaitPhase, JointCommand, JointReference, ProMPWeights

    from hexo_common.signing import create_key_file

    from ..demo import control
    from ..demo.processes import NodeProcess, free_domain_id, ros_env
    tmp = tempfile.mkdtemp(prefix="hexo-bench-graph-")
    key = os.path.join(tmp, "command.key")
    create_key_file(key)
    env = ros_env(domain_id=free_domain_id(random.Random(os.getpid()), 100, 200), extra={"HEXO_KEY_FILE": key})
    os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
    model = os.path.join(tmp, "model.json")
    _model(model)
    context = rclpy.context.Context()
    rclpy.init(context=context)
    out: dict = {}
    try:
        # 1. generator jitter on the wall clock
        gen = NodeProcess.node("hexo_motion", "promp_generator", tmp, env, params={"model_file": model})
        listener = _Listener({REFERENCE: (JointReference, True)}, context)
        pub = listener.node.create_publisher(GaitPhase, GAIT_PHASE, qos_profile_sensor_data)
        time.sleep(2.0)
        start = time.monotonic()
        next_t = start
        while time.monotonic() - start < seconds:
            t = time.time()
            for leg, off in (("left", 0.0), ("right", 0.5)):
                msg = GaitPhase(leg=leg, phase=(t / 1.1 + off) % 1.0, phase_rate=1 / 1.1, valid=True)
                msg.header.stamp.sec, msg.header.stamp.nanosec = seconds_to_sec_nanosec(t)
                pub.publish(msg)
            next_t += 0.0025
            time.sleep(max(0.0, next_t - time.monotonic()))
        refs = list(listener.data[REFERENCE])
        listener.close()
        gen.stop()
        refs = refs[len(refs) // 10:]                      # skip the start-up
        stamps = np.array([to_sec(m.header.stamp) for _, m in refs])
        arrivals = np.array([a for a, _ in refs])
        out["reference_rate_hz"] = float((len(refs) - 1) / (arrivals[-1] - arrivals[0])) if len(refs) > 1 else 0.0
        out["reference_period_jitter_ms"] = _quantiles(np.abs(np.diff(stamps) - 0.002) * 1e3)
        out["reference_arrival_jitter_ms"] = _quantiles(np.abs(np.diff(arrivals) - 0.002) * 1e3)
        out["reference_held"] = int(sum(1 for _, m in refs if m.status == m.HOLD))
        out["reference_count"] = len(refs)

        # 2. heel strike -> new weights live, closed loop on simulated time
        listener = _Listener({GAIT_EVENTS: (GaitEvent, True), PROMP_WEIGHTS: (ProMPWeights, True),
                              STATUS: (ExoStatus, "status"), REFERENCE: (JointReference, True),
                              COMMAND_SENT: (JointCommand, True)}, context)
        common = {"use_sim_time": True}
        procs = [NodeProcess.node("hexo_motion", "gait_phase", tmp, env, params=common),
                 NodeProcess.node("hexo_motion", "promp_generator", tmp, env, params={**common, "model_file": model}),
                 NodeProcess.node("hexo_motion", "pibb_adapter", tmp, env, params={**common, "model_file": model})]
        time.sleep(3.0)
        sim = NodeProcess.module("hexo_motion.demo.sim_host", tmp, env, label="sim_host",
                                 args=["--subject", "new_short_light", "--duration", str(2 * seconds),
                                       "--rate", str(rate), "--channel", "hexo_bench"])
        operator = NodeProcess.module("hexo_motion.demo.operator", tmp, env, label="operator")
        sim.wait(4 * seconds / rate + 60)
        time.sleep(0.5)
        for p in (*procs, operator, sim):
            p.stop()
        listener.close()
        data = listener.data
        from hexo_common.signing import load_key
        record = control.record_from_messages(
            [(int(a * 1e9), 0, m) for a, m in data[STATUS]],
            [(int(a * 1e9), 0, m) for a, m in data[REFERENCE]],
            [(int(a * 1e9), 0, m) for a, m in data[COMMAND_SENT]],
            topics=[t for t, v in data.items() if v], key=load_key(key))
        summary = control.summarize(record, control.load_limits())
        out["control"] = control.public(summary)
        out["refused"] = control.refusal(summary, "run")

        t = to_sec
        strikes = [(m.leg, t(m.event_time)) for _, m in listener.data[GAIT_EVENTS]
                   if m.type == m.HEEL_STRIKE and m.accepted]
        weights = [(m.leg, t(m.header.stamp)) for _, m in listener.data[PROMP_WEIGHTS]]
        delays = []
        for leg, ts in strikes:
            later = [tw for lw, tw in weights if lw == leg and tw >= ts]
            if later and min(later) - ts < 1.0:
                delays.append((min(later) - ts) * 1e3)
        out["heel_strike_to_weights_ms"] = _quantiles(delays)
        out["closed_loop_rate"] = rate
    finally:
        rclpy.shutdown(context=context)
        os.remove(key)                  # the key of this run only; the logs stay in tmp
    out["logs"] = tmp
    return out


def main(args) -> int:
    result = run(seconds=args.seconds, rate=args.rate)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        r, j, a, h = (result["reference_rate_hz"], result["reference_period_jitter_ms"],
                      result["reference_arrival_jitter_ms"], result["heel_strike_to_weights_ms"])
        print(f"reference: {r:.0f} Hz received; period jitter (stamps) p50 {j.get('p50', float('nan')):.3f} ms, "
              f"p99 {j.get('p99', float('nan')):.3f} ms; arrival jitter p50 {a.get('p50', float('nan')):.3f} ms, "
              f"p99 {a.get('p99', float('nan')):.3f} ms")
        if result.get("reference_held"):
            print(f"  ({result['reference_held']} of {result['reference_count']} references held: the generator's "
                  "phase input was stale)")
        print(format_closed_loop(result))
    return 0


def format_closed_loop(result: dict) -> str:
    """The closed-loop lines: its command-path accounting, then heel strike -> weights, or instead
    "this run safe-stopped (...)" when it was not under control."""
    c, h = result["control"], result["heel_strike_to_weights_ms"]
    reasons = ", ".join(f"{r} x{n}" for r, n in c["safe_stop_reasons"].items())
    lines = [f"closed loop at {result['closed_loop_rate']} x: safe stops {c['safe_stops']}"
             + (f" ({reasons})" if reasons else "") + f", interlock trips {c['interlock_trips']}, operator resets "
             f"{c['operator_resets']}, held references {c['held']} of {c['references']} "
             f"({100 * c['held_fraction']:.1f} %), envelope-limited generator {c['generator_limited']} / bridge "
             f"{c['bridge_limited']} of {c['commands']} commands, envelope violations {c['violations']}"]
    if result.get("refused"):
        lines.append(f"{result['refused']}: no closed-loop timing from it")
    else:
        lines.append(f"heel strike -> new weights at the generator (n={h.get('n')}): p50 {h.get('p50', float('nan')):.1f} ms, "
                     f"p99 {h.get('p99', float('nan')):.1f} ms (simulated time, closed loop at {result['closed_loop_rate']} x)")
    return "\n".join(lines)
