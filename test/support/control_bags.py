"""Synthetic closed-loop stage bags with known answers, written with the project's bag writer.

A stage: the wearer walks a known smooth gait (cycles of `stride` s, left heel strikes at
k * stride, right ones half a stride later); the generator's reference is the wearer's motion plus
a constant offset on the left joints (so every scored cycle's R is exactly that offset); the
bridge's commands follow the reference at 200 Hz; /hexo/status at 10 Hz says STARTUP until
`enable_at`, then the drives are on until a safe stop (latched to the end) and BRIDGE_SHUTDOWN
after the walk. Positions can get injected steps and held intervals; every array written is kept
on the returned Stage so a test can compute its expectations independently of the bag.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from hexo_msgs.msg import (AdaptationReport, ExoStatus, GaitEvent, GaitPhase, JointCommand, JointReference,
                           SimGroundTruth)
from sensor_msgs.msg import JointState

from hexo_motion.bag import Rosbag2McapWriter
from hexo_motion.core.promp import ProMP

JOINTS = ("left_hip", "left_knee", "right_hip", "right_knee")
N_BASIS = 8
PRIOR = {"left_hip": 0.2, "left_knee": 0.7, "right_hip": 0.3, "right_knee": 0.6}
REF_RATE, CMD_RATE, JS_RATE, GT_RATE, STATUS_RATE = 500.0, 200.0, 250.0, 100.0, 10.0
LIMITS = {"left_hip": dict(position_min=-0.5, position_max=1.2, velocity_max=6.0, acceleration_max=200.0),
          "left_knee": dict(position_min=-0.05, position_max=1.6, velocity_max=10.0, acceleration_max=300.0),
          "right_hip": dict(position_min=-0.5, position_max=1.2, velocity_max=6.0, acceleration_max=200.0),
          "right_knee": dict(position_min=-0.05, position_max=1.6, velocity_max=10.0, acceleration_max=300.0)}


def limits():
    from hexo_common.joint_limits import JointLimits
    return JointLimits.from_mapping(LIMITS)


def constant_model() -> ProMP:
    """Equal weights on a normalised basis: a constant trajectory PRIOR[j] per joint."""
    mean = np.concatenate([np.full(N_BASIS, PRIOR[j]) for j in JOINTS])
    return ProMP(JOINTS, num_basis=N_BASIS, mean_w=mean, cov_w=0.01 * np.eye(len(JOINTS) * N_BASIS))


def gait(t, stride):
    """(len(t), 4) wearer positions (rad): smooth, inside the limits, at most ~4 rad/s, ~40 rad/s^2."""
    t = np.asarray(t, float)
    zl, zr = t / stride, t / stride - 0.5
    def leg(z):
        hip = 0.2 + 0.35 * np.cos(2 * np.pi * z) + 0.05 * np.sin(4 * np.pi * z)
        knee = 0.7 + 0.55 * np.sin(2 * np.pi * z - 2.0) + 0.1 * np.cos(4 * np.pi * z)
        return hip, knee
    lh, lk = leg(zl)
    rh, rk = leg(zr)
    return np.column_stack([lh, lk, rh, rk])


def stamp(t: float) -> Time:
    ns = int(round(t * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


@dataclass
class Stage:
    cycles: int = 8
    stride: float = 1.0
    enable_at: float = 0.5                      # first status with the drives on
    stops: list = field(default_factory=list)   # [(t, reason)] safe stops (latched to the end)
    reset_after_stop: float | None = None       # s after each stop when an operator reset clears it
    held: list = field(default_factory=list)    # [(a, b)] reference status HOLD
    bump: list = field(default_factory=list)    # [(a, b, rad)] smooth extra reference offset (e.g. while held)
    ref_offset: tuple = (0.01, -0.02)           # left hip/knee reference - wearer
    ref_steps: list = field(default_factory=list)   # [(t, joint, rad)] a step added from t on
    cmd_steps: list = field(default_factory=list)
    ref_drop: list = field(default_factory=list)    # indices of reference samples the recording lacks
    limited: list = field(default_factory=list)     # [(a, b)] reference status LIMITED
    cmd_limited: list = field(default_factory=list)  # [(a, b)] envelope_limited on the left knee
    first_before: tuple = (0.1, 0.12)
    key: bytes | None = None                     # sign the references with this key
    foreign: list = field(default_factory=list)  # [(a, b, rad)] a second publisher: references at +1 ms, signed
    foreign_key: bytes | None = None             # with this other key (None: unsigned), `rad` off
    effort: float = 2.0
    closed_loop: bool = True
    # filled by write():
    arrays: dict = field(default_factory=dict)

    @property
    def end(self) -> float:
        return self.cycles * self.stride + 0.3

    def off_at(self, t) -> np.ndarray:
        """True where the drives are off (by the status this stage writes)."""
        t = np.asarray(t, float)
        off = t < self.enable_at if self.closed_loop else np.ones(t.shape, bool)
        for ts, _ in self.stops:
            until = ts + self.reset_after_stop if self.reset_after_stop is not None else math.inf
            off |= (t >= ts) & (t < until)
        return off


def _in(t, spans):
    m = np.zeros(np.shape(t), bool)
    for a, b, *_ in spans:
        m |= (t >= a) & (t < b)
    return m


def write(stage: Stage, path) -> "pathlib.Path":  # noqa: F821
    s = stage
    out = []                                     # (t, topic, msg, sequence)
    t_ref = np.arange(0.0, s.end, 1.0 / REF_RATE)
    q_ref = gait(t_ref, s.stride)
    q_ref[:, 0] += s.ref_offset[0]
    q_ref[:, 1] += s.ref_offset[1]
    for a, b, amp in s.bump:
        sel = (t_ref >= a) & (t_ref < b)
        q_ref[sel, :2] += amp * np.sin(np.pi * (t_ref[sel, None] - a) / (b - a)) ** 2
    for t0, j, d in s.ref_steps:
        q_ref[t_ref >= t0, j] += d
    status = np.where(_in(t_ref, s.held), JointReference.HOLD,
                      np.where(_in(t_ref, s.limited), JointReference.LIMITED, JointReference.OK))
    keep = np.ones(t_ref.size, bool)
    keep[list(s.ref_drop)] = False
    signer = foreign_signer = None
    if s.key is not None or s.foreign_key is not None:
        from hexo_common.ros_signing import sign_message
        from hexo_common.signing import LINK_GENERATOR, Signer
        signer = Signer(s.key, LINK_GENERATOR) if s.key is not None else None
        foreign_signer = Signer(s.foreign_key, LINK_GENERATOR) if s.foreign_key is not None else None
    if s.closed_loop:
        for k in np.flatnonzero(keep):
            m = JointReference(joint_names=list(JOINTS), position=q_ref[k].tolist(), velocity=[0.0] * 4,
                               status=int(status[k]))
            m.header.stamp = stamp(t_ref[k])
            out.append((t_ref[k], "/hexo/reference", sign_message(signer, m) if signer else m, k + 1))
        n_foreign = 0
        for a, b, rad in s.foreign:
            for t in t_ref[(t_ref >= a) & (t_ref < b)] + 0.001:
                n_foreign += 1
                q = gait([t], s.stride)[0] + rad
                m = JointReference(joint_names=list(JOINTS), position=q.tolist(), velocity=[0.0] * 4, status=0)
                m.header.stamp = stamp(t)
                out.append((t, "/hexo/reference", sign_message(foreign_signer, m) if foreign_signer else m, n_foreign))
        s.arrays["foreign"] = n_foreign
    t_cmd = np.arange(0.0, s.end, 1.0 / CMD_RATE)
    q_cmd = gait(t_cmd, s.stride)
    q_cmd[:, 0] += s.ref_offset[0]
    q_cmd[:, 1] += s.ref_offset[1]
    for t0, j, d in s.cmd_steps:
        q_cmd[t_cmd >= t0, j] += d
    cmd_on = ~s.off_at(t_cmd)
    lim = _in(t_cmd, s.cmd_limited)
    seq = 0
    if s.closed_loop:
        for k in np.flatnonzero(cmd_on):
            seq += 1
            m = JointCommand(joint_names=list(JOINTS), position=q_cmd[k].tolist(), velocity=[0.0] * 4, mode=0,
                             envelope_limited=[False, bool(lim[k]), False, False])
            m.header.stamp = stamp(t_cmd[k])
            out.append((t_cmd[k], "/hexo/command_sent", m, seq))
    t_js = np.arange(0.0, s.end, 1.0 / JS_RATE)
    q_js = gait(t_js, s.stride)
    for k, t in enumerate(t_js):
        m = JointState(name=list(JOINTS), position=q_js[k].tolist(), velocity=[0.0] * 4, effort=[s.effort] * 4)
        m.header.stamp = stamp(t)
        out.append((t, "/hexo/joint_states", m, k + 1))
    t_gt = np.arange(0.0, s.end, 1.0 / GT_RATE)
    q_gt = gait(t_gt, s.stride)
    for k, t in enumerate(t_gt):
        m = SimGroundTruth(subject="synthetic", joint_names=list(JOINTS), wearer_position=q_gt[k].tolist())
        m.header.stamp = stamp(t)
        out.append((t, "/hexo/sim/ground_truth", m, k + 1))
        p = GaitPhase(leg="left", phase=float((t / s.stride) % 1.0), phase_rate=1.0 / s.stride, valid=True)
        p.header.stamp = stamp(t)
        out.append((t, "/hexo/gait_phase", p, k + 1))
    strikes = np.arange(0, s.cycles + 1) * s.stride
    for k, t in enumerate(strikes):
        for leg, tt in (("left", t), ("right", t + 0.5 * s.stride)):
            if tt >= s.end:
                continue
            e = GaitEvent(leg=leg, type=GaitEvent.HEEL_STRIKE, accepted=True, cycle_valid=k > 0,
                          cycle_duration=s.stride, cycle_index=k, source="force")
            e.event_time = stamp(tt)
            e.header.stamp = stamp(tt + 0.01)
            out.append((tt + 0.01, "/hexo/gait_events", e, 2 * k + (leg == "right") + 1))
        if s.closed_loop:
            r = AdaptationReport(leg="left", update_index=k, cycle_index=k, joint_names=["left_hip", "left_knee"],
                                 cost_before=list(s.first_before), cost_after=[0.0, 0.0], update_time=0.005)
            r.header.stamp = stamp(t + 0.02)
            out.append((t + 0.02, "/hexo/adaptation", r, k + 1))
    t_st = np.arange(0.0, s.end, 1.0 / STATUS_RATE)
    off = s.off_at(t_st)
    for k, t in enumerate(t_st):
        m = ExoStatus(joint_names=list(JOINTS))
        m.header.stamp = stamp(t)
        if off[k]:
            reason = "STARTUP"
            for ts, why in s.stops:
                if t >= ts:
                    reason = why
            m.safe_stop_active, m.safe_stop_reason, m.mode, m.mode_name = True, reason, 3, "SAFE_STOP"
        else:
            m.mode, m.mode_name = 1, "ZERO_FORCE"
        out.append((t, "/hexo/status", m, k + 1))
    end = ExoStatus(joint_names=list(JOINTS), safe_stop_active=True, safe_stop_reason="BRIDGE_SHUTDOWN", mode=3,
                    mode_name="SAFE_STOP")
    end.header.stamp = stamp(s.end + 0.05)
    out.append((s.end + 0.05, "/hexo/status", end, len(t_st) + 1))
    diag = DiagnosticArray(status=[DiagnosticStatus(name="hexo_can_bridge: commands", values=[
        KeyValue(key="safe_stop_trips", value=str(len(s.stops)))])])
    diag.header.stamp = stamp(s.end)
    out.append((s.end, "/diagnostics", diag, 1))

    types = {"/hexo/reference": "hexo_msgs/msg/JointReference", "/hexo/command_sent": "hexo_msgs/msg/JointCommand",
             "/hexo/joint_states": "sensor_msgs/msg/JointState", "/hexo/sim/ground_truth": "hexo_msgs/msg/SimGroundTruth",
             "/hexo/gait_phase": "hexo_msgs/msg/GaitPhase", "/hexo/gait_events": "hexo_msgs/msg/GaitEvent",
             "/hexo/adaptation": "hexo_msgs/msg/AdaptationReport", "/hexo/status": "hexo_msgs/msg/ExoStatus",
             "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"}
    out.sort(key=lambda x: x[0])
    with Rosbag2McapWriter(path, fsync=False) as w:
        for topic, type_name in types.items():
            w.add_topic(topic, type_name)
        for t, topic, msg, sq in out:
            w.write_message(topic, msg, int(round((t + 0.001) * 1e9)), sequence=sq)
    s.arrays = {**s.arrays, "t_ref": t_ref[keep], "q_ref": q_ref[keep], "ref_status": status[keep], "ref_seq": np.flatnonzero(keep) + 1,
                "t_cmd": t_cmd[cmd_on], "q_cmd": q_cmd[cmd_on], "strikes": strikes}
    return path
