"""`ros2 run hexo_motion gait_phase`: heel strikes, toe-offs and the continuous phase of each leg.

Thin shell around core.gait_events (force detector with hysteresis relative to body weight,
refractory time, plausibility checks; gyroscope fallback) and core.gait_phase (phase z in [0, 1)
and phase rate, re-anchored at each accepted heel strike, never running backwards):
  in   /hexo/shoe_forces   hexo_msgs/ShoeForces (heel + forefoot load per foot, N)
       <left|right>_gyro_topic  sensor_msgs/Imu of the shank/foot (optional fallback)
  out  /hexo/gait_phase    hexo_msgs/GaitPhase per leg at the sensor rate
       /hexo/gait_events   hexo_msgs/GaitEvent (accepted and rejected, with the reason)
       /diagnostics        accepted/rejected counts, last rejection, input freshness
"""
from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Imu

from hexo_msgs.msg import GaitEvent as GaitEventMsg
from hexo_msgs.msg import GaitPhase, ShoeForces

from ..core.gait_events import HEEL_STRIKE, DetectorSettings, leg_event_tracker
from ..core.gait_phase import GaitPhaseTracker, PhaseEstimator
from .ros_util import sensor_qos, diagnostic, now_sec, spin_node, to_sec, to_stamp

RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
CORE_LEG = {"left": "L", "right": "R"}


class GaitPhaseNode(Node):
    def __init__(self):
        super().__init__("gait_phase")
        p = self.declare_parameters("", [
            ("shoe_topic", "/hexo/shoe_forces"),
            ("phase_topic", "/hexo/gait_phase"),
            ("events_topic", "/hexo/gait_events"),
            ("body_weight", 0.0),
            ("on_fraction", 0.20),
            ("off_fraction", 0.05),
            ("refractory", 0.3),
            ("min_cycle", 0.4),
            ("max_cycle", 3.0),
            ("initial_cycle", 1.1),
            ("left_gyro_topic", ""),
            ("right_gyro_topic", ""),
            ("gyro_axis", 1),
            ("gyro_sign", 1.0),
            ("stale_timeout", 0.1),
        ])
        par = {x.name: x.value for x in p}
        self.trackers: dict[str, GaitPhaseTracker] = {}
        self.gyro_axis = int(par["gyro_axis"])
        if self.gyro_axis not in (0, 1, 2):
            raise ValueError(f"gyro_axis must be 0, 1 or 2, got {self.gyro_axis}")
        for leg, core_leg in CORE_LEG.items():
            settings = DetectorSettings(
                body_weight=par["body_weight"] if par["body_weight"] > 0 else None,
                on_fraction=par["on_fraction"], off_fraction=par["off_fraction"], refractory_s=par["refractory"],
                min_cycle_s=par["min_cycle"], max_cycle_s=par["max_cycle"],
                gyro=bool(par[f"{leg}_gyro_topic"]), gyro_sign=par["gyro_sign"])
            self.trackers[leg] = GaitPhaseTracker(leg_event_tracker(core_leg, settings),
                                                  PhaseEstimator(core_leg, initial_cycle_s=par["initial_cycle"]))
            if settings.gyro:
                self.create_subscription(Imu, par[f"{leg}_gyro_topic"],
                                         lambda m, leg=leg: self.on_gyro(leg, m), qos_profile_sensor_data)
        self.stale_timeout = float(par["stale_timeout"])
        self.last_input = {leg: -math.inf for leg in CORE_LEG}
        self.last_time = {leg: -math.inf for leg in CORE_LEG}
        self.last_state = {leg: None for leg in CORE_LEG}
        self.cycle_index = {leg: 0 for leg in CORE_LEG}
        self.counters = {"heel_strikes": 0, "toe_offs": 0, "rejected": 0, "invalid_cycles": 0, "samples": 0}
        self.last_rejection = ""
        self.pub_phase = self.create_publisher(GaitPhase, par["phase_topic"], qos_profile_sensor_data)
        self.pub_event = self.create_publisher(GaitEventMsg, par["events_topic"], RELIABLE)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", RELIABLE)
        self.create_subscription(ShoeForces, par["shoe_topic"], self.on_shoes, sensor_qos())
        self.create_timer(self.stale_timeout / 2, self.on_watch)
        self.create_timer(1.0, self.on_diagnostics)

    # ------------------------------------------------------------------ inputs
    def on_shoes(self, msg: ShoeForces) -> None:
        self.counters["samples"] += 1
        header_t = to_sec(msg.header.stamp)
        for leg, heel, fore, stamp in (("left", msg.left_heel, msg.left_forefoot, msg.left_stamp),
                                       ("right", msg.right_heel, msg.right_forefoot, msg.right_stamp)):
            t = to_sec(stamp) if (stamp.sec or stamp.nanosec) else header_t
            if t <= self.last_time[leg]:
                continue                       # this foot's value did not change in this message
            self._step(leg, t, heel=heel, forefoot=fore)

    def on_gyro(self, leg: str, msg: Imu) -> None:
        rate = (msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z)[self.gyro_axis]
        self._step(leg, to_sec(msg.header.stamp), gyro_rate=rate)

    def _step(self, leg: str, t: float, **sample) -> None:
        t = max(t, self.last_time[leg])        # two sources: never step the phase backwards
        self.last_time[leg] = t
        self.last_input[leg] = now_sec(self)
        state, events = self.trackers[leg].update(t, **sample)
        self.last_state[leg] = state
        for e in events:
            self.publish_event(leg, e)
        self.publish_phase(leg, state, valid=state.valid and state.calibrated)

    def on_watch(self) -> None:
        """Input stopped: say so (valid = false) instead of letting the last phase look current."""
        now = now_sec(self)
        for leg, state in self.last_state.items():
            if state is not None and now - self.last_input[leg] > self.stale_timeout:
                self.publish_phase(leg, state, valid=False, stamp=now)

    # ------------------------------------------------------------------ outputs
    def publish_event(self, leg: str, e) -> None:
        msg = GaitEventMsg()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.leg = leg
        msg.type = GaitEventMsg.HEEL_STRIKE if e.type == HEEL_STRIKE else GaitEventMsg.TOE_OFF
        msg.event_time = to_stamp(e.time)
        msg.accepted, msg.reason, msg.cycle_valid = bool(e.accepted), e.reason, bool(e.cycle_valid)
        msg.cycle_duration = float(e.cycle_duration) if math.isfinite(e.cycle_duration) else 0.0
        msg.source = e.source
        if e.type == HEEL_STRIKE:
            if e.accepted:
                self.cycle_index[leg] += 1
                self.counters["heel_strikes"] += 1
                if not e.cycle_valid and self.cycle_index[leg] > 1:
                    self.counters["invalid_cycles"] += 1
            msg.cycle_index = self.cycle_index[leg]
        else:
            self.counters["toe_offs"] += int(e.accepted)
        if not e.accepted:
            self.counters["rejected"] += 1
            self.last_rejection = f"{leg} {e.type} at {e.time:.3f}: {e.reason}"
            self.get_logger().warn(f"rejected {self.last_rejection}", throttle_duration_sec=2.0)
        self.pub_event.publish(msg)

    def publish_phase(self, leg: str, state, valid: bool, stamp: float | None = None) -> None:
        msg = GaitPhase()
        msg.header.stamp = to_stamp(state.time if stamp is None else stamp)
        msg.leg = leg
        msg.phase = float(state.phase)
        msg.phase_rate = float(state.rate)
        msg.cycle_duration = float(state.cycle_duration)
        msg.cycle_index = self.cycle_index[leg]
        msg.in_stance = bool(self.trackers[leg].events.force.in_contact) if self.trackers[leg].events.force else False
        msg.valid = bool(valid)
        msg.source = "gyro" if (self.trackers[leg].events.gyro is not None
                                and not self.trackers[leg].events.force_active(state.time)) else "force"
        self.pub_phase.publish(msg)

    def on_diagnostics(self) -> None:
        level = DiagnosticStatus.WARN if self.counters["rejected"] else DiagnosticStatus.OK
        values = {**self.counters, "last_rejection": self.last_rejection,
                  **{f"{leg}.cycle_duration": f"{t.phase.cycle_duration:.3f}" for leg, t in self.trackers.items()}}
        self.pub_diag.publish(diagnostic(self, "hexo_motion: gait_phase", level, self.last_rejection or "ok", values))


def main(args=None):
    raise SystemExit(spin_node(GaitPhaseNode, args))
