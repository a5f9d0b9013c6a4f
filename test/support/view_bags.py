"""A small synthetic session bag for the bag view tests, written with hexo_motion.bag's writer.

10 s, cycle T = 1 s, right leg half a cycle after the left; joint angle q_j(z) = A_j sin(2 pi z) +
B_j (`q_true`), measured = reference + MEASURED_OFFSET; one PI^BB report per heel strike with R =
0.1/k before and 0.08/k after; the bridge ACTIVE until STOP_AT, then SAFE STOP (REFERENCE_TIMEOUT).
"""
from __future__ import annotations

import math

T0_NS = 1_700_000_000_000_000_000
DURATION = 10.0
CYCLE = 1.0
STOP_AT = 7.0
MEASURED_OFFSET = 0.02
JOINTS = ["left_hip", "left_knee", "right_hip", "right_knee"]
AMPL = [0.3, 0.6, 0.35, 0.55]
BIAS = [0.2, 0.5, 0.25, 0.45]


def q_true(j: int, z: float) -> float:
    return AMPL[j] * math.sin(2 * math.pi * z) + BIAS[j]


def phase_of(leg: str, t: float) -> tuple[float, int]:
    u = t / CYCLE + (0.5 if leg == "right" else 0.0)
    return u % 1.0, int(u)


def heel_strikes(leg: str) -> list[float]:
    """Times (s since the start) of the leg's heel strikes within the bag (phase back to 0)."""
    offset = 0.0 if leg == "left" else 0.5 * CYCLE
    return [k * CYCLE - offset for k in range(1, int(DURATION / CYCLE) + 1) if 0 < k * CYCLE - offset < DURATION]


def write_bag(path) -> dict:
    """Write the bag at `path` (a folder); returns {topic: message count}."""
    from builtin_interfaces.msg import Time
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from hexo_msgs.msg import AdaptationReport, ExoStatus, GaitEvent, GaitPhase, JointCommand, JointReference
    from sensor_msgs.msg import JointState

    from hexo_motion.bag import Rosbag2McapWriter, qos_dict

    def stamp(t):
        ns = T0_NS + int(round(t * 1e9))
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    events = []     # (t, topic, msg)
    for i in range(int(DURATION * 200)):
        t = i / 200.0
        zs = {leg: phase_of(leg, t)[0] for leg in ("left", "right")}
        zj = [zs["left"], zs["left"], zs["right"], zs["right"]]
        ref = [q_true(j, zj[j]) for j in range(4)]
        events.append((t, "/hexo/joint_states", JointState(name=JOINTS, position=[r + MEASURED_OFFSET for r in ref])))
        events[-1][2].header.stamp = stamp(t)
        msg = JointReference(joint_names=JOINTS, position=ref, velocity=[0.0] * 4, position_sigma=[0.02] * 4, status=0)
        msg.header.stamp = stamp(t)
        events.append((t + 1e-4, "/hexo/reference", msg))
        if i % 2 == 0:
            for leg in ("left", "right"):
                z, k = phase_of(leg, t)
                p = GaitPhase(leg=leg, phase=z, phase_rate=1 / CYCLE, cycle_duration=CYCLE, cycle_index=k,
                              in_stance=z < 0.6, valid=True, source="force")
                p.header.stamp = stamp(t)
                events.append((t + 2e-4, "/hexo/gait_phase", p))
        if i % 2 == 0 and t < STOP_AT:
            events.append((t + 3e-4, "/hexo/command_sent", JointCommand(joint_names=JOINTS, position=ref,
                                                                        velocity=[0.0] * 4, mode=0,
                                                                        envelope_limited=[False] * 4)))
        if i % 10 == 0:
            stopped = t >= STOP_AT
            st = ExoStatus(mode=3 if stopped else 2, mode_name="SAFE_STOP" if stopped else "ASSIST",
                           joint_names=JOINTS, joint_enabled=[not stopped] * 4, joint_fault=[False] * 4,
                           battery_voltage=48.0, temperature=30.0, heartbeat_age=0.01,
                           safe_stop_active=stopped, safe_stop_reason="REFERENCE_TIMEOUT" if stopped else "")
            st.header.stamp = stamp(t)
            events.append((t + 4e-4, "/hexo/status", st))
        if i % 200 == 0:
            d = DiagnosticArray()
            d.status = [DiagnosticStatus(level=bytes([2 if t >= STOP_AT else 0]), name="hexo_can_bridge: commands",
                                         message="sending commands", values=[KeyValue(key="trips_REFERENCE_TIMEOUT",
                                                                                       value="1" if t >= STOP_AT else "0")])]
            events.append((t + 5e-4, "/diagnostics", d))
    for leg in ("left", "right"):
        for k, t in enumerate(heel_strikes(leg), start=1):
            ev = GaitEvent(leg=leg, type=0, event_time=stamp(t), accepted=True, cycle_valid=True,
                           cycle_duration=CYCLE, cycle_index=k, source="force")
            events.append((t + 6e-4, "/hexo/gait_events", ev))
            rep = AdaptationReport(leg=leg, update_index=k, cycle_index=k, joint_names=JOINTS[:2] if leg == "left"
                                   else JOINTS[2:], cost_before=[0.1 / k] * 2, cost_after=[0.08 / k] * 2,
                                   total_cost_before=0.1 / k, total_cost_after=0.08 / k, num_rollouts=8,
                                   num_steps=100, cost_mode="tracking")
            events.append((t + 0.01, "/hexo/adaptation", rep))
    events.sort(key=lambda e: e[0])
    types = {"/hexo/joint_states": "sensor_msgs/msg/JointState", "/hexo/reference": "hexo_msgs/msg/JointReference",
             "/hexo/gait_phase": "hexo_msgs/msg/GaitPhase", "/hexo/command_sent": "hexo_msgs/msg/JointCommand",
             "/hexo/status": "hexo_msgs/msg/ExoStatus", "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
             "/hexo/gait_events": "hexo_msgs/msg/GaitEvent", "/hexo/adaptation": "hexo_msgs/msg/AdaptationReport"}
    with Rosbag2McapWriter(path) as bag:
        for topic, type_name in types.items():
            bag.add_topic(topic, type_name, offered_qos=[qos_dict()])
        for t, topic, msg in events:
            ns = T0_NS + int(round(t * 1e9))
            bag.write_message(topic, msg, ns)
        counts = bag.topic_message_counts()
    return counts
