"""The whole live graph over a REAL vcan0 (issue 4, section 6, "also run in the vcan VM group"):
`sim` -> SocketCAN -> `can_bridge` -> gait_phase -> promp_generator -> reference -> bridge ->
command frames -> sim, with the PI^BB adapter updating at each heel strike; every node its own
process, DDS shared memory only.

Python runs ~15x slower inside the TCG VM, so the simulation is paced at a small fraction of real
time (`--rate`, all nodes on its /clock) and the walk is short: this checks that the closed loop
WORKS over real SocketCAN (heel strikes detected from CAN shoe frames, weights adapted,
references encoded into command frames reach the drives and respect the limits). How much it
adapts is measured by the host-side closed-loop tests, which run the same nodes longer."""
from __future__ import annotations

import math
import sys
import time

import numpy as np
import pytest

import vcanutil

NAMES = ["left_hip", "left_knee", "right_hip", "right_knee"]
LIMITS = {"position_min": [-0.5, -0.05, -0.5, -0.05], "position_max": [1.2, 1.6, 1.2, 1.6],
          "velocity_max": [6.0, 10.0, 6.0, 10.0]}   # config/hexo_motion.yaml, in NAMES order
BRIDGE_DT = 0.005                                    # the bridge's command cycle (DBC)


def _ros(params: dict) -> list[str]:
    out = ["--ros-args"]
    for k, v in params.items():
        v = ("true" if v else "false") if isinstance(v, bool) else v
        out += ["-p", f"{k}:={v}"]
    return out


def test_the_closed_loop_runs_over_real_socketcan(vcan_channel, spawn, tmp_path):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from support.live_model import training_model_file
    from hexo_msgs.msg import AdaptationReport, JointCommand, JointReference, SimGroundTruth

    from hexo_common.signing import create_key_file

    model = training_model_file(tmp_path, seconds=8.0, dt=0.01)
    key = str(tmp_path / "command.key")
    create_key_file(key)       # every node of this run signs / verifies with it ($HEXO_KEY_FILE)
    env = {"HEXO_KEY_FILE": key}
    raw_spawn = spawn
    spawn = lambda argv, name=None: raw_spawn(argv, name=name, env=env)  # noqa: E731
    scale = vcanutil.timeout_scale()
    rate = 0.5 / scale                       # what the host tests use, divided by the slowdown
    walk = 4.5                               # simulated seconds: 3-4 cycles per leg
    sim_time = {"use_sim_time": True}
    # Timeouts are on the /clock (sim time), so they need no scaling by the rate; the margins here
    # are for the VM's bursty /clock delivery. Zero-force mode: the joints follow the wearer, not
    # the reference, so the tracking-error interlock is out of this test (it has its own).
    spawn(["can_bridge", *_ros({**sim_time, "interface": "socketcan", "channel": vcan_channel,
                                "sensor_timeout": 0.05, "tracking_error_max": 3.0,
                                "reference_future_tolerance": 0.1,
                                # signature timestamps are wall clock: the VM may take seconds per message
                                "signature_max_age": max(1.0, scale), "signature_future_tolerance": max(0.5, 0.5 * scale)})],
          name="can_bridge")
    spawn(["gait_phase", *_ros(sim_time)], name="gait_phase")
    spawn(["promp_generator", *_ros({**sim_time, "model_file": str(model), "stale_timeout": 0.1})],
          name="promp_generator")
    # The bridge stamps frames with its /clock at receive (SocketCAN kernel stamps are wall time);
    # in the VM that clock lags in bursts, so samples come coarser than on a real bus: allow
    # 0.2 s gaps in a cycle here (the host tests keep the 50 ms default).
    # target_memory 0 (the paper's rule: the target is the cycle just walked), so that each update
    # provably does not worsen the fit to the cycle it reports on (asserted below).
    spawn(["pibb_adapter", *_ros({**sim_time, "model_file": str(model), "max_gap": 0.2, "target_memory": 0.0,
                                  "state_file": str(tmp_path / "state.json")})], name="pibb_adapter")

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("vcan_closed_loop_listener", context=ctx)
    got = {"report": [], "ref": [], "gt": [], "sent": []}
    qos = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(AdaptationReport, "/hexo/adaptation", got["report"].append, qos)
    node.create_subscription(JointReference, "/hexo/reference", got["ref"].append, qos)
    node.create_subscription(SimGroundTruth, "/hexo/sim/ground_truth", got["gt"].append, qos)
    node.create_subscription(JointCommand, "/hexo/command_sent", got["sent"].append, qos)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        # Node start-up in the VM is slow; the walk starts once they had time to come up.
        end = time.monotonic() + max(20.0, 2.5 * scale)
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
        sim = spawn(["sim", "--interface", "socketcan", "--channel", vcan_channel, "--subject", "new_short_light",
                     "--seed", "4", "--duration", str(walk), "--rate", f"{rate:.4f}"], name="sim")
        # The operator enables the drives once references flow (as in the demo): the signed
        # reset of the bridge, then the simulated ARM's own reset.
        spawn([sys.executable, "-m", "hexo_motion.demo.operator", "--timeout", str(walk / rate)], name="operator")
        deadline = time.monotonic() + walk / rate * 2.0 + 30.0 * scale
        while sim.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        end = time.monotonic() + max(3.0, 0.5 * scale)   # the last reports and ground truth in flight
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
        assert sim.poll() == 0, f"sim did not finish its {walk} s walk: {sim.log_path.read_text()[-2000:]}"
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)

    reports = got["report"]
    assert {r.leg for r in reports} == {"left", "right"}, f"{len(reports)} adaptation reports"
    for r in reports:
        assert all(math.isfinite(x) for x in [*r.cost_before, *r.cost_after])
        # One update on the cycle it was computed from never makes that cycle's fit worse.
        assert r.total_cost_after <= r.total_cost_before + 1e-9
    refs = got["ref"]
    assert len(refs) > 50
    pos = np.array([m.position for m in refs])
    vel = np.array([m.velocity for m in refs])
    assert np.all(pos >= np.array(LIMITS["position_min"]) - 1e-12)
    assert np.all(pos <= np.array(LIMITS["position_max"]) + 1e-12)
    assert np.all(np.abs(vel) <= np.array(LIMITS["velocity_max"]) + 1e-12)
    # What the bridge put on the bus (/hexo/command_sent, after its own envelope) reached the
    # simulated drives over CAN: their reference equals a sent command within the command frame's
    # quantization (1e-3 rad is far above it) ...
    sent = [m for m in got["sent"] if list(m.joint_names) == NAMES]
    assert len(sent) > 50, f"{len(got['sent'])} /hexo/command_sent messages"
    cmd = np.array([m.position for m in sent])
    tracked = np.array([[dict(zip(m.joint_names, m.reference_position))[n] for n in NAMES] for m in got["gt"]
                        if all(math.isfinite(x) for x in m.reference_position)])
    assert tracked.shape[0] > 10, "no command frame reached the simulated drives"
    nearest = np.min(np.abs(tracked[:, None, :] - cmd[None, :, :]).max(axis=2), axis=1)
    assert np.median(nearest) < 1e-3, np.round(np.percentile(nearest, [50, 90, 100]), 5)
    # ... the commands never step faster than the velocity limit, even when the VM delivered the
    # references in bursts ...
    t = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in sent])
    # (a message is one 5 ms tick of the bridge; its stamps are the bursty /clock of the VM)
    steps = np.abs(np.diff(cmd, axis=0))
    allowed = np.array(LIMITS["velocity_max"])[None, :] * np.maximum(np.diff(t), BRIDGE_DT)[:, None]
    assert np.all(steps <= allowed + 1e-9), f"{int(np.sum(steps > allowed + 1e-9))} steps over the limit"
    assert np.all(cmd >= np.array(LIMITS["position_min"]) - 1e-12) and np.all(cmd <= np.array(LIMITS["position_max"]) + 1e-12)
    # ... and they follow the generator's references: the bridge's envelope passes a feasible
    # reference unchanged and only lags where the VM's bursty delivery made it step (measured in the
    # VM: drives' reference vs the nearest published one, median 1.7 mrad).
    near_ref = np.min(np.abs(cmd[:, None, :] - pos[None, :, :]).max(axis=2), axis=1)
    assert np.median(near_ref) < 0.02, np.round(np.percentile(near_ref, [50, 90, 100]), 4)
