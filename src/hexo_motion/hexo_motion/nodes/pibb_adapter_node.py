"""`ros2 run hexo_motion pibb_adapter`: one PI^BB update of a leg's ProMP weights per heel strike.

Thin shell around core.online_adapter (cost_mode "tracking", the paper's method) and
core.torque_adapter (cost_mode "interaction_torque", the black-box case):
  in   /hexo/joint_states  sensor_msgs/JointState (position rad; effort = interaction torque Nm)
       /hexo/gait_events   hexo_msgs/GaitEvent (accepted heel strikes close a cycle)
  out  /hexo/promp_weights hexo_msgs/ProMPWeights (the leg's new weights; the generator adopts them
                           at that leg's next heel strike)
       /hexo/adaptation    hexo_msgs/AdaptationReport (R before/after, K, E, update time, converged)
       /diagnostics        refused cycles with their reasons, updates, state file

`target_memory` (default 0.5; 0 = the paper's last-cycle target) averages recent cycles into
each update's target (why: core/online_adapter.py).

The weights it publishes are signed (hexo_common.ros_signing, link LINK_ADAPTER, key from the
parameter `key_file`, "" = $HEXO_KEY_FILE or ~/.config/hexo/command.key): without a readable,
private key file the node refuses to start with the key error; the generator rejects unsigned,
forged or replayed weights.

No input crashes the node; refused inputs are counted per reason (``rejected.<reason>`` in
/diagnostics, throttled log):
  joint states (core.online_adapter.select_joint_sample): duplicate_joint, unknown_joint,
  missing_joint, length_mismatch, non_finite_position, position_out_of_range (`max_position`),
  and in the black-box mode non_finite_effort, effort_out_of_range (`max_effort`);
  stamps of joint states and heel strikes (core.gait_phase.StampGate, on the node's clock):
  zero_stamp, no_clock, future_stamp (> `future_tolerance` s ahead), stale_stamp (joint states
  older than `max_age` s, heel strikes older than `max_event_age` s: a replayed or dead source;
  a cycle is processed as a whole, so samples that arrive late are still good), out_of_order;
  gait events: unknown_leg, unknown_event_type; pending_overflow (more than `max_pending` heel
  strikes waiting for joint data: the oldest is dropped); bug (an exception that escaped the
  checks: the input is dropped, the node goes on).
A backward time jump (the clock's jump callback, a joint-state stamp more than `jump_back` s
behind the last, or the clock reading before the last sample's arrival) drops every leg's
partial cycle and pending heel strikes (logged, counted as ``time_jumps``): the next accepted
heel strike opens a fresh cycle, so no cycle ever spans the jump.

The state (weights, exploration covariance, update target, update count, RNG; in the black-box
mode also its rollouts and the weights being executed) is written atomically to
`state_file` after every update and restored on start (`resume`, default true). A corrupt state
file stops the node with a clear error instead of silently restarting the adaptation.
"""
from __future__ import annotations

import math
import os
import time
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from hexo_common.ros_signing import sign_message, signer_from_node
from hexo_common.signing import LINK_ADAPTER
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from hexo_msgs.msg import AdaptationReport, GaitEvent, ProMPWeights

from ..core import promp_io
from ..core.cycles import phase_from_times
from ..core.gait_phase import StampGate
from ..core.online_adapter import (AdapterConfig, CycleRejected, LegAdapter, SampleRejected, load_adapter_state,
                                   save_adapter_state, select_joint_sample, validate_cycle)
from ..core.pibb import PIBBConfig
from ..core.torque_adapter import TorqueAdapterConfig, TorqueCostAdapter
from .input_guard import InputGuard, on_backward_jump
from .ros_util import sensor_qos, LEGS, diagnostic, now_sec, spin_node, to_sec

RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)


def leg_of(joint: str) -> str:
    """'left' or 'right' from a joint name (the convention the generator uses too)."""
    for leg in LEGS:
        if joint.startswith(leg):
            return leg
    raise ValueError(f"cannot tell the leg of joint {joint!r} (names must start with 'left' or 'right')")


class _LegBuffer:
    """Joint samples of one leg since its last accepted heel strike."""

    def __init__(self, maxlen: int = 20000):
        self.times: deque[float] = deque(maxlen=maxlen)
        self.positions: deque[np.ndarray] = deque(maxlen=maxlen)
        self.efforts: deque[np.ndarray] = deque(maxlen=maxlen)
        self.last_strike: float | None = None
        self.pending: list[tuple[float, int, bool]] = []  # (strike time, cycle index, cycle valid)

    def take(self, t0: float, t1: float):
        t = np.fromiter(self.times, float, len(self.times))
        keep = (t >= t0) & (t < t1)
        q = np.array(self.positions)[keep] if keep.any() else np.zeros((0, 0))
        e = np.array(self.efforts)[keep] if keep.any() else np.zeros((0, 0))
        # Drop everything before the new cycle start.
        while self.times and self.times[0] < t1:
            self.times.popleft()
            self.positions.popleft()
            self.efforts.popleft()
        return t[keep], q, e

    def clear(self) -> int:
        """Drop the partial cycle and the pending strikes; returns how many strikes were pending."""
        pending = len(self.pending)
        self.times.clear()
        self.positions.clear()
        self.efforts.clear()
        self.pending.clear()
        self.last_strike = None
        return pending


class PibbAdapterNode(Node):
    def __init__(self, **node_kwargs):
        super().__init__("pibb_adapter", **node_kwargs)     # node_kwargs: context, parameter_overrides (tests)
        p = self.declare_parameters("", [
            ("model_file", ""),
            ("state_file", ""),
            ("resume", True),
            ("cost_mode", "tracking"),
            ("joint_states_topic", "/hexo/joint_states"),
            ("events_topic", "/hexo/gait_events"),
            ("weights_topic", "/hexo/promp_weights"),
            ("report_topic", "/hexo/adaptation"),
            ("num_rollouts", 50),
            ("num_steps", 150),
            ("iterations_per_cycle", 20),
            ("exploration_scale", 4.0),
            ("target_memory", 0.5),
            ("seed", 0),
            ("max_gap", 0.05),
            ("torque.update_every", 4),
            ("torque.reuse", 12),
            ("torque.credit", "per_basis"),
            ("future_tolerance", 0.05),
            ("max_age", 5.0),
            ("max_event_age", 5.0),
            ("jump_back", 0.5),
            ("max_position", 3.2),
            ("max_effort", 500.0),
            ("max_pending", 8),
        ])
        par = {x.name: x.value for x in p}
        if not par["model_file"]:
            raise ValueError("parameter model_file is required (a ProMP model written by hexo-learn)")
        if par["cost_mode"] not in ("tracking", "interaction_torque"):
            raise ValueError(f"cost_mode must be 'tracking' or 'interaction_torque', got {par['cost_mode']!r}")
        # The key first: without it nothing this node publishes would be accepted.
        self.signer = signer_from_node(self, LINK_ADAPTER)          # raises SigningKeyError (a ValueError)
        self.par = par
        self.model = promp_io.load(par["model_file"])
        self.cost_mode = par["cost_mode"]
        self.state_file = par["state_file"]
        self.joints = list(self.model.joint_names)
        n = self.model.num_basis
        self.config = AdapterConfig(num_steps=par["num_steps"], iterations_per_cycle=par["iterations_per_cycle"],
                                    exploration_scale=par["exploration_scale"], max_gap=par["max_gap"],
                                    target_memory=par["target_memory"],
                                    pibb=PIBBConfig(num_rollouts=par["num_rollouts"], exploration="adapt",
                                                    adaptation_rate=0.5, covariance_floor=1e-6))
        self.adapters: dict[str, LegAdapter] = {}
        self.torque: dict[str, TorqueCostAdapter] = {}
        self.leg_joints: dict[str, list[str]] = {}
        self.leg_index: dict[str, np.ndarray] = {}
        rng = np.random.SeedSequence(int(par["seed"])).spawn(len(LEGS))
        for leg, seed in zip(LEGS, rng):
            names = [j for j in self.joints if leg_of(j) == leg]
            if not names:
                continue
            idx = np.array([self.joints.index(j) for j in names])
            flat = (idx[:, None] * n + np.arange(n)).reshape(-1)
            mean, cov = self.model.mean_w[flat], self.model.cov_w[np.ix_(flat, flat)]
            self.adapters[leg] = LegAdapter(leg, names, self.model.basis, mean, cov, self.config,
                                            rng=np.random.default_rng(seed))
            self.torque[leg] = TorqueCostAdapter(mean, cov, TorqueAdapterConfig(
                update_every=par["torque.update_every"], reuse=par["torque.reuse"], credit=par["torque.credit"]),
                rng=np.random.default_rng(seed.spawn(1)[0]), basis=self.model.basis)
            self.leg_joints[leg] = names
            self.leg_index[leg] = idx
        self.black_box = self.cost_mode == "interaction_torque"
        self.active = self.torque if self.black_box else self.adapters   # the adapters that update
        self.resumed = False
        if self.state_file and par["resume"] and os.path.exists(self.state_file):
            load_adapter_state(self.state_file, self.adapters,               # raises AdapterStateError
                               self.torque if self.black_box else None)
            self.resumed = True
            self.get_logger().info(f"resumed from {self.state_file}: " + ", ".join(
                f"{leg} {a.updates} updates" for leg, a in self.active.items()))
        self.buffers = {leg: _LegBuffer() for leg in self.adapters}
        self.guard = InputGuard(self)
        self.joint_gate = StampGate(par["future_tolerance"], par["max_age"], par["jump_back"])
        self.event_gates = {leg: StampGate(par["future_tolerance"], par["max_event_age"], math.inf)
                            for leg in self.adapters}
        self.last_arrival = -math.inf
        self.counters = {"updates": 0, "cycles_refused": 0, "events_ignored": 0, "samples": 0,
                         "time_jumps": 0}
        self.last_refusal = ""
        self.last_jump = ""
        self.version = sum(a.updates for a in self.adapters.values())
        self.pub_w = self.create_publisher(ProMPWeights, par["weights_topic"], RELIABLE)
        self.pub_report = self.create_publisher(AdaptationReport, par["report_topic"], RELIABLE)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", RELIABLE)
        self.create_subscription(JointState, par["joint_states_topic"], self.guard.wrap(self.on_joints), sensor_qos())
        self.create_subscription(GaitEvent, par["events_topic"], self.guard.wrap(self.on_event), RELIABLE)
        self.create_timer(1.0, self.guard.wrap(self.on_diagnostics))
        self._jump_handle = on_backward_jump(self, self.guard.wrap(self.reset, "on_clock_jump"))
        self.get_logger().info(
            f"PI^BB adapter: cost_mode {self.cost_mode}, model {par['model_file']}, "
            f"state {self.state_file or '(not persisted)'}, K={par['num_rollouts']}, E={par['num_steps']}, "
            + (f"update every {par['torque.update_every']} cycles, credit {par['torque.credit']}"
               if self.black_box else
               f"{par['iterations_per_cycle']} iterations/cycle, target_memory {par['target_memory']}"))
        if self.resumed:
            for leg in self.adapters:              # make the generator use the resumed weights
                self.publish_weights(leg, self.torque[leg].executing if self.black_box
                                     else self.adapters[leg].weights)

    # ------------------------------------------------------------------ inputs
    def reset(self, why: str) -> None:
        """After a backward time jump: every leg's partial cycle and pending heel strikes are
        dropped (a cycle must never span the jump); the next accepted strike opens a new cycle."""
        dropped = {leg: buf.clear() for leg, buf in self.buffers.items()}
        self.joint_gate.reset()
        for gate in self.event_gates.values():
            gate.reset()
        self.last_arrival = -math.inf
        self.counters["time_jumps"] += 1
        self.last_jump = why
        self.get_logger().warn(f"time jump ({why}): partial cycles dropped, pending heel strikes dropped "
                               f"({', '.join(f'{leg} {n}' for leg, n in dropped.items())})",
                               throttle_duration_sec=1.0)

    def on_joints(self, msg: JointState) -> None:
        t = to_sec(msg.header.stamp)
        now = now_sec(self)
        if now < self.last_arrival - 0.1:
            self.reset(f"node clock {now:.3f} s is before the last joint sample's arrival {self.last_arrival:.3f} s")
        try:
            pos, eff = select_joint_sample(msg.name, msg.position, msg.effort, self.joints,
                                           max_position=self.par["max_position"], max_effort=self.par["max_effort"],
                                           need_effort=self.black_box)
        except SampleRejected as why:
            self.guard.reject(why.reason, str(why))
            return
        reason = self.joint_gate.check(t, now)
        if reason == "time_jump":
            self.reset(f"joint state stamp went back from {self.joint_gate.last:.3f} to {t:.3f} s")
            reason = self.joint_gate.check(t, now)
        if reason is not None:
            # out_of_order includes a repeated stamp (a bridge stamping on a coarse /clock, a
            # replayed burst): keep the first, so a cycle's time axis stays strictly increasing.
            self.guard.reject(reason, f"joint state stamp {t:.3f} s at clock {now:.3f} s")
            return
        self.joint_gate.accept(t)
        self.last_arrival = now
        self.counters["samples"] += 1
        for leg, buf in self.buffers.items():
            idx = self.leg_index[leg]
            buf.times.append(t)
            buf.positions.append(pos[idx])
            buf.efforts.append(eff[idx])
            self._process_pending(leg, t)

    def on_event(self, msg: GaitEvent) -> None:
        if msg.leg not in ("left", "right"):
            self.guard.reject("unknown_leg", f"gait event for leg {msg.leg[:40]!r}")
            return
        if msg.type not in (GaitEvent.HEEL_STRIKE, GaitEvent.TOE_OFF):
            self.guard.reject("unknown_event_type", f"gait event type {msg.type}")
            return
        if msg.type != GaitEvent.HEEL_STRIKE or not msg.accepted or msg.leg not in self.buffers:
            self.counters["events_ignored"] += 1
            return
        strike = to_sec(msg.event_time)
        gate = self.event_gates[msg.leg]
        reason = gate.check(strike, now_sec(self))
        if reason is not None:
            self.guard.reject(reason, f"{msg.leg} heel strike at {strike:.3f} s, clock {now_sec(self):.3f} s")
            return
        gate.accept(strike)
        buf = self.buffers[msg.leg]
        if len(buf.pending) >= int(self.par["max_pending"]):
            old = buf.pending.pop(0)
            self.guard.reject("pending_overflow", f"{msg.leg}: heel strike at {old[0]:.3f} s dropped "
                              f"(no joint data up to it yet)")
        buf.pending.append((strike, int(msg.cycle_index), bool(msg.cycle_valid)))
        self._process_pending(msg.leg, buf.times[-1] if buf.times else -np.inf)

    def _process_pending(self, leg: str, latest: float) -> None:
        """Close the cycles of queued heel strikes once joint data up to the strike has arrived."""
        buf = self.buffers[leg]
        while buf.pending and latest >= buf.pending[0][0]:
            strike, cycle_index, cycle_valid = buf.pending.pop(0)
            if buf.last_strike is not None and strike <= buf.last_strike:
                self.counters["events_ignored"] += 1            # duplicate or out of order
                continue
            t, q, e = buf.take(buf.last_strike if buf.last_strike is not None else np.inf, strike)
            t0, buf.last_strike = buf.last_strike, strike
            if t0 is None:                                      # the first strike only opens a cycle
                continue
            if not cycle_valid:
                self.counters["cycles_refused"] += 1
                self.last_refusal = f"{leg} cycle {cycle_index}: the gait-phase node marked it invalid"
                continue
            self._finish_cycle(leg, t, q, e, t0, strike, cycle_index)

    # ------------------------------------------------------------------ the update
    def _finish_cycle(self, leg, t, q, e, t0, t1, cycle_index) -> None:
        adapter = self.adapters[leg]
        if self.black_box:
            self._torque_cycle(leg, e, t, t0, t1, cycle_index)
            return
        try:
            res = adapter.update_on_cycle(t, q, t0, t1, cycle_index=cycle_index)
        except CycleRejected as why:
            self.counters["cycles_refused"] += 1
            self.last_refusal = f"{leg} cycle {cycle_index}: {why}"
            self.get_logger().warn(f"refused {self.last_refusal}")
            return
        self.counters["updates"] += 1
        self.publish_weights(leg, res.weights)
        trust = float(self.model.mahalanobis(self._full(leg, res.weights)))
        self.publish_report(leg, res.update_index, cycle_index, res.cost_before, res.cost_after,
                            res.update_time, res.converged, res.num_rollouts, res.num_steps, trust,
                            num_samples=len(t))
        self.persist()

    def _torque_cycle(self, leg, e, t, t0, t1, cycle_index) -> None:
        adapter = self.torque[leg]
        try:
            validate_cycle(t, e, self.config, t0, t1)
            z = phase_from_times(t, t0, t1)
            cost = TorqueCostAdapter.cycle_cost(e)
        except (CycleRejected, ValueError) as why:
            self.counters["cycles_refused"] += 1
            self.last_refusal = f"{leg} cycle {cycle_index}: {why}"
            self.get_logger().warn(f"refused {self.last_refusal}")
            return
        start = time.perf_counter()
        updated = adapter.record_cycle(z, e)
        executing = adapter.next_weights()
        elapsed = time.perf_counter() - start
        self.counters["updates"] += int(updated)
        self.publish_weights(leg, executing)
        rms = np.full(len(self.leg_joints[leg]), np.sqrt(cost / max(1, len(self.leg_joints[leg]))))
        self.publish_report(leg, adapter.updates, cycle_index, rms, rms, elapsed, False, 1, t.size,
                            float(self.model.mahalanobis(self._full(leg, adapter.mean))), num_samples=len(t))
        self.persist()

    def _full(self, leg: str, leg_weights: np.ndarray) -> np.ndarray:
        """The model's full weight vector with this leg's blocks replaced (others at their means)."""
        n = self.model.num_basis
        w = self.model.mean_w.copy()
        for k, j in enumerate(self.leg_index[leg]):
            w[j * n:(j + 1) * n] = leg_weights[k * n:(k + 1) * n]
        return w

    # ------------------------------------------------------------------ outputs
    def publish_weights(self, leg: str, weights: np.ndarray) -> None:
        self.version += 1
        msg = ProMPWeights()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.leg = leg
        msg.joint_names = self.leg_joints[leg]
        msg.num_basis = self.model.num_basis
        msg.basis_width = float(self.model.basis.width)
        msg.mean = np.asarray(weights, dtype=float).tolist()
        msg.update_count = self.active[leg].updates
        msg.version = self.version
        self.pub_w.publish(sign_message(self.signer, msg))        # sign after the last change

    def publish_report(self, leg, update_index, cycle_index, before, after, elapsed, converged, k, e, trust, *,
                       num_samples: int):
        r = AdaptationReport()
        r.header.stamp = self.get_clock().now().to_msg()
        r.leg, r.update_index, r.cycle_index = leg, int(update_index), int(cycle_index)
        r.joint_names = self.leg_joints[leg]
        r.cost_before, r.cost_after = [float(x) for x in before], [float(x) for x in after]
        r.total_cost_before = float(np.sqrt(np.mean(np.square(before))))
        r.total_cost_after = float(np.sqrt(np.mean(np.square(after))))
        r.num_rollouts, r.num_steps, r.num_samples = int(k), int(e), int(num_samples)
        r.update_time, r.trust_distance, r.converged = float(elapsed), trust, bool(converged)
        r.cost_mode = self.cost_mode
        self.pub_report.publish(r)

    def persist(self) -> None:
        if self.state_file:
            save_adapter_state(self.state_file, self.adapters, extra={"model_file": self.get_parameter("model_file").value},
                               torque=self.torque if self.black_box else None)

    def on_diagnostics(self) -> None:
        level = DiagnosticStatus.WARN if (self.counters["cycles_refused"] or self.guard.total
                                          or self.counters["time_jumps"]) else DiagnosticStatus.OK
        values = {**self.counters, "state_file": self.state_file or "(not persisted)", "resumed": self.resumed,
                  "last_refusal": self.last_refusal, **self.guard.values(), "last_time_jump": self.last_jump,
                  **{f"{leg}.updates": a.updates for leg, a in self.adapters.items()}}
        self.pub_diag.publish(diagnostic(self, "hexo_motion: pibb_adapter", level,
                                         self.guard.last or self.last_refusal or "ok", values))

    def close(self) -> None:
        if self.counters["updates"]:
            self.persist()


def main(args=None):
    raise SystemExit(spin_node(PibbAdapterNode, args))
