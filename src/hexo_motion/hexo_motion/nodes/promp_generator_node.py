"""`ros2 run hexo_motion promp_generator`: the 4-joint reference from each leg's gait phase.

Thin shell around core.reference_generator.ReferenceGenerator:
  in   /hexo/gait_phase    hexo_msgs/GaitPhase     (both legs, `leg` field)
       /hexo/promp_weights hexo_msgs/ProMPWeights  (adapted weights of one leg; adopted at its next heel strike)
  out  /hexo/reference     hexo_msgs/JointReference at `rate` Hz (default 500): position, velocity, +-sigma
       /hexo/reference_preview trajectory_msgs/JointTrajectory, one cycle ahead (visualisation; what a
                           ros2_control JointTrajectoryController could consume)
       /diagnostics        clamps, trust-region projections, holds, adopted/rejected weights (1 Hz)
"""
from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy, qos_profile_sensor_data
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from hexo_msgs.msg import GaitPhase, JointReference, ProMPWeights

from ..core import promp_io
from ..core.reference_generator import STATUS_HOLD, STATUS_LIMITED, ReferenceGenerator
from ..core.safety import JointLimits
from .ros_util import diagnostic, now_sec, spin_node, to_sec

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)


def leg_of(joint: str) -> str:
    for leg in ("left", "right"):
        if joint.startswith(leg):
            return leg
    raise ValueError(f"cannot tell the leg of joint {joint!r} (names must start with 'left' or 'right')")


class PrompGeneratorNode(Node):
    def __init__(self):
        super().__init__("promp_generator")
        p = self.declare_parameters("", [
            ("model_file", ""),
            ("rate", 500.0),
            ("phase_topic", "/hexo/gait_phase"),
            ("weights_topic", "/hexo/promp_weights"),
            ("reference_topic", "/hexo/reference"),
            ("preview_topic", "/hexo/reference_preview"),
            ("preview_points", 50),
            ("blend_phase", 0.1),
            ("stale_timeout", 0.1),
            ("trust_radius", 5.0),
            ("limits.position_min", [-0.5, -0.05, -0.5, -0.05]),
            ("limits.position_max", [1.2, 1.6, 1.2, 1.6]),
            ("limits.velocity_max", [6.0, 10.0, 6.0, 10.0]),
        ])
        par = {x.name: x.value for x in p}
        if not par["model_file"]:
            raise ValueError("parameter model_file is required (a ProMP model written by hexo-learn)")
        model = promp_io.load(par["model_file"])
        joints = list(model.joint_names)
        limits = JointLimits(joints, par["limits.position_min"], par["limits.position_max"], par["limits.velocity_max"])
        self.core = ReferenceGenerator(joints, {j: leg_of(j) for j in joints}, model.basis, model.mean_w,
                                       model.cov_w, limits, trust_radius=par["trust_radius"],
                                       blend_phase=par["blend_phase"], stale_timeout=par["stale_timeout"])
        self.joints = joints
        self.preview_points = int(par["preview_points"])
        self.pub_ref = self.create_publisher(JointReference, par["reference_topic"], RELIABLE)
        self.pub_preview = self.create_publisher(JointTrajectory, par["preview_topic"], RELIABLE)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", RELIABLE)
        self.create_subscription(GaitPhase, par["phase_topic"], self.on_phase, qos_profile_sensor_data)
        self.create_subscription(ProMPWeights, par["weights_topic"], self.on_weights, RELIABLE)
        self.create_timer(1.0 / par["rate"], self.on_tick)
        self.create_timer(1.0, self.on_diagnostics)
        self.create_timer(0.5, self.on_preview)
        self.published = 0
        self.get_logger().info(f"ProMP generator: {model!r} from {par['model_file']}, {par['rate']:.0f} Hz")

    def on_phase(self, msg: GaitPhase) -> None:
        if msg.leg not in self.core.legs:
            self.get_logger().warn(f"phase for unknown leg {msg.leg!r}", throttle_duration_sec=5.0)
            return
        self.core.set_phase(msg.leg, msg.phase, msg.phase_rate, to_sec(msg.header.stamp), msg.valid)

    def on_weights(self, msg: ProMPWeights) -> None:
        legs = [msg.leg] if msg.leg else list(self.core.legs)
        for leg in legs:
            if leg not in self.core.legs:
                self.get_logger().error(f"weights for unknown leg {leg!r} refused")
                return
            expected = [j for j in self.joints if leg_of(j) == leg]
            names = [j for j in msg.joint_names if leg_of(j) == leg]
            if names != expected or msg.num_basis != self.core.basis.num_basis:
                self.core.counters["weights_rejected"] += 1
                self.get_logger().error(f"weights for joints {list(msg.joint_names)} x {msg.num_basis} refused: "
                                        f"model has {expected} x {self.core.basis.num_basis}")
                return
            n = self.core.basis.num_basis
            w = np.asarray(msg.mean, dtype=float).reshape(-1, n)
            rows = [list(msg.joint_names).index(j) for j in expected]
            ok, reason, dist = self.core.set_weights(leg, w[rows].reshape(-1), version=msg.version)
            log = self.get_logger().info if ok else self.get_logger().error
            log(f"weights v{msg.version} for {leg} leg: {reason} (trust distance {dist:.2f})")

    def on_tick(self) -> None:
        now = now_sec(self)
        ref = self.core.reference(now)
        if ref is None:
            return
        msg = JointReference()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.joint_names = self.joints
        msg.position = ref.position.tolist()
        msg.velocity = ref.velocity.tolist()
        msg.position_sigma = ref.sigma.tolist()
        msg.status = {STATUS_HOLD: JointReference.HOLD, STATUS_LIMITED: JointReference.LIMITED}.get(ref.status, JointReference.OK)
        self.pub_ref.publish(msg)
        self.published += 1

    def on_preview(self) -> None:
        """One cycle of the mean reference (current weights) from each leg's present phase."""
        if not all(s.seen_valid and s.rate > 0 for s in self.core.legs.values()):
            return
        traj = JointTrajectory()
        traj.header.stamp = self.get_clock().now().to_msg()
        traj.joint_names = self.joints
        slowest = min(s.rate for s in self.core.legs.values())
        for k in range(self.preview_points):
            dt = k / self.preview_points / slowest
            pt = JointTrajectoryPoint()
            pos, vel = np.zeros(len(self.joints)), np.zeros(len(self.joints))
            for state in self.core.legs.values():
                z = (state.phase + state.rate * dt) % 1.0
                phi, dphi = self.core.basis.values_and_derivatives(np.array(z))
                pos[state.joints] = state.weights @ phi
                vel[state.joints] = state.weights @ dphi * state.rate
            pos, vel, _ = self.core.limits.clamp(pos, vel)
            pt.positions, pt.velocities = pos.tolist(), vel.tolist()
            pt.time_from_start = Duration(sec=int(dt), nanosec=int((dt % 1.0) * 1e9))
            traj.points.append(pt)
        self.pub_preview.publish(traj)

    def on_diagnostics(self) -> None:
        c = dict(self.core.counters)
        held = [leg for leg, s in self.core.legs.items() if s.held]
        level = DiagnosticStatus.WARN if held or c["limited_samples"] else DiagnosticStatus.OK
        message = f"holding {held} (stale phase)" if held else "ok"
        values = {**c, "published": self.published,
                  **{f"{leg}.weights_version": s.version for leg, s in self.core.legs.items()}}
        self.pub_diag.publish(diagnostic(self, "hexo_motion: promp_generator", level, message, values))


def main(args=None):
    raise SystemExit(spin_node(PrompGeneratorNode, args))
