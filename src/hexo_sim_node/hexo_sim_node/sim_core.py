"""The whole simulation (wearer + exoskeleton + sensors) on a fixed tick, speaking the DBC.

No ROS here: the demo, the tests and the ROS node all drive this class. Each tick (dt, by
default the greatest common divisor of the DBC cycle times = 1 ms):

1. received frames are drained from the bus (non-blocking) and applied: joint commands,
   safe-stop; malformed ones become EXO_FAULT reports, never a reference. A command frame is
   applied only if its CRC and DLC are right (else COMMAND_CRC), its values are in the DBC range
   (else JOINT_LIMIT) and its sequence counter advanced by 1..MAX_COUNTER_STEP since the last
   command frame of that joint (up to 3 lost frames are tolerated): a repeated (frozen) counter or
   a larger jump (backwards, or a second sender interleaving its own sequence) rejects the frame
   with fault COMMAND_COUNTER, and the next frame is judged against the rejected one's counter
   (so a restarted sender is accepted from its second frame on, a frozen one never). Only
   rejected frames -> the drives' command timeout -> latched SAFE_STOP (see exoskeleton.py);
2. for every frame the DBC says the exoskeleton sends and whose cycle time divides the tick
   count, the value is computed at exactly this instant from the true state, sensor noise is
   added, the value is clipped to the signal's DBC range (sensor saturation) and the frame is
   encoded through the shared codec (hexo_can_bridge.protocol.Protocol: IDs, scales, counters
   and CRCs come from config/hexo.dbc and config/can_mapping.yaml only) and sent;
3. the ground truth of this instant is kept in ``truth`` (see GroundTruth; it is refreshed on
   every tick that sends a periodic frame, i.e. at least every 2 ms).

Deterministic for a given seed: the wearer's walk and the sensor noise use separate streams
spawned from the seed, so enabling noise does not change the walk.

    sim = SimCore(subject="train_1", seed=3, bus=can.Bus(interface="virtual", channel="hexo"))
    sim.run_for(10.0)                # as fast as possible
    sim.run_for(5.0, real_time=True) # paced to the wall clock
    sim.truth.wearer.position, sim.truth.joints.torque, sim.events
    sim.receive_frame(msg)           # apply a command frame without a bus
    sim.muted = {"SHOE_L"}           # a sensor goes silent (staleness tests)
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import reduce
from typing import Callable

import can
import numpy as np

from hexo_can_bridge.protocol import FrameError, HLC_NODE, Protocol, RangeError
from hexo_common.joints import LEGS

from .fast_codec import SensorEncoder
from .exoskeleton import FAULTS, MODES, ExoParams, Exoskeleton, JointOutput
from .imu import BackForceSensors, ImuState, PelvisImuModel, ShankImuModel
from .shoes import ShoeModel
from .subjects import SubjectProfile, get_subject, load_config
from .wearer import JOINTS, VirtualWearer, WearerState


@dataclass
class GroundTruth:
    """The simulation's truth at time t (what hexo_msgs/SimGroundTruth carries)."""

    t: float                        # s, simulation time (frame timestamps are time_offset + t)
    subject: str
    wearer: WearerState             # true angles the wearer produces, phases, strides
    joints: JointOutput             # actual joint angles, interaction torque, measured values, reference
    shoe_forces: np.ndarray         # (2, 2) N noise-free [[heel_L, fore_L], [heel_R, fore_R]]
    imu: ImuState                   # the IMU the bus carries (pelvis or a shank, see imu_location)
    pelvis: ImuState                # pelvis motion (drives the shoe load and the back sensors)
    last_heel_strike: np.ndarray    # (2,) s, last heel strike <= t per leg
    last_toe_off: np.ndarray        # (2,) s, last toe-off <= t per leg
    exo_mode: int                   # EXO_STATUS.mode value


@dataclass
class _Periodic:
    name: str
    period_ticks: int
    kind: str


def _gcd_ms(times_s) -> float:
    ms = [int(round(t * 1000.0)) for t in times_s if t]
    return reduce(math.gcd, ms) / 1000.0 if ms else 0.001


#: Largest accepted advance of a command frame's sequence counter (1 = none lost, 4 = 3 lost).
MAX_COUNTER_STEP = 4


class SimCore:
    def __init__(self, subject: str | SubjectProfile = "normative", seed: int = 0, bus=None,
                 protocol: Protocol | None = None, mode: str = "zero_force", noise_scale: float = 1.0,
                 dt: float | None = None, subjects_path=None, exo_params: ExoParams | None = None,
                 time_offset: float = 0.0, imu_location: str = "pelvis"):
        self.profile = subject if isinstance(subject, SubjectProfile) else get_subject(subject, subjects_path)
        if exo_params is None:
            exo_params = ExoParams.from_config(load_config(subjects_path).get("exoskeleton"))
        # A codec of our own: its TX sequence counters must not be shared with a bridge.
        self.protocol = protocol or Protocol.load()
        self.encoder = SensorEncoder(self.protocol)
        self.bus = bus
        self.time_offset = float(time_offset)
        self.noise_scale = float(noise_scale)
        walk_ss, noise_ss = np.random.SeedSequence(seed).spawn(2)
        self.wearer = VirtualWearer(self.profile, seed=int(walk_ss.generate_state(1)[0]))
        self._rng = np.random.default_rng(noise_ss)
        self.exo = Exoskeleton(exo_params, mode=mode, rng=self._rng, noise_scale=noise_scale)
        self.shoes = ShoeModel(self.profile.weight_kg)
        self.imu_model = PelvisImuModel(self.profile)
        if imu_location not in ("pelvis", "left_shank", "right_shank"):
            raise ValueError(f"imu_location must be 'pelvis', 'left_shank' or 'right_shank', got {imu_location!r}")
        self.imu_location = imu_location
        self.shank_imu = ShankImuModel(self.profile, imu_location.split("_")[0]) if imu_location != "pelvis" else None
        self.back_sensors = BackForceSensors()
        # Shoe sensors are not perfectly calibrated: a gain and an offset per sensor, per run.
        n = exo_params.noise
        self._shoe_gain = 1.0 + self.noise_scale * n["shoe_gain_cv"] * self._rng.standard_normal((2, 2))
        self._shoe_offset = self.noise_scale * n["shoe_offset_n"] * self._rng.standard_normal((2, 2))
        self._check_protocol()
        self._build_schedule(dt)
        self.tick = 0
        self.truth: GroundTruth | None = None
        self.events: list[tuple[float, str, str]] = []   # true (time, leg, 'heel_strike'|'toe_off')
        self._events_until = 0.0
        self.frame_counts: dict[str, int] = {}
        self.tx_errors = 0
        self.send_timeout = 0.0
        #: Frame names not sent (a sensor that stopped, for staleness tests); "*" mutes all.
        self.muted: set[str] = set()
        self.rx_counts: dict[str, int] = {"command": 0, "safe_stop": 0, "rejected": 0, "ignored": 0,
                                          "rejected_counter": 0}
        self._cmd_counter: dict[int, int] = {}  # joint -> counter of the last command frame judged
        self._fault_rotation = 0
        self._faults_reported: set = set()
        self._joint_index = {j.name: i for i, j in enumerate(self.protocol.mapping.joints)}

    # -------------------------------------------------------------------------------- set-up
    def _check_protocol(self) -> None:
        m = self.protocol.mapping
        names = tuple(j.name for j in m.joints)
        if names != JOINTS:
            raise ValueError(f"the mapping's joints {names} must be {JOINTS} (the simulated HEXO's 4 joints, in order)")
        st = m.status["status"]
        for label, value in MODES.items():
            if self.protocol.choice_value(st.frame, st.signal("mode"), label) != value:
                raise ValueError(f"DBC value table {st.frame}.mode: {label} is not {value}")
        ft = m.status["fault"]
        for label, value in FAULTS.items():
            if self.protocol.choice_value(ft.frame, ft.signal("code"), label) != value:
                raise ValueError(f"DBC value table {ft.frame}.{ft.signal('code')}: {label} is not {value}")

    def _build_schedule(self, dt: float | None) -> None:
        m = self.protocol.mapping
        kinds = {}
        for j in m.joints:
            kinds[j.encoder.frame] = ("encoder", j.name)
            kinds[j.torque.frame] = ("torque", j.name)
        for group, ff in m.imu.items():
            kinds[ff.frame] = ("imu", group)
        for w in m.wrenches:
            kinds[w.force.frame] = ("wrench_force", w.name)
            kinds[w.torque.frame] = ("wrench_torque", w.name)
        for side, ff in m.shoes.items():
            kinds[ff.frame] = ("shoe", side)
        kinds[m.status["status"].frame] = ("status", "")
        kinds[m.status["heartbeat"].frame] = ("heartbeat", "")
        kinds[m.status["fault"].frame] = ("fault", "")
        self._kinds = kinds
        sent = [s for s in self.protocol.frames if HLC_NODE not in s.senders]
        unknown = [s.name for s in sent if s.name not in kinds]
        if unknown:
            raise ValueError(f"DBC frames {unknown} are sent by the exoskeleton but the mapping does not say what they carry")
        self.dt = float(dt) if dt else _gcd_ms(s.cycle_time_s for s in sent)
        self._periodic: list[_Periodic] = []
        for s in sent:
            if not s.cycle_time_s:
                continue
            ticks = s.cycle_time_s / self.dt
            if abs(ticks - round(ticks)) > 1e-6:
                raise ValueError(f"{s.name}: cycle time {s.cycle_time_s} s is not a multiple of dt={self.dt} s")
            self._periodic.append(_Periodic(s.name, int(round(ticks)), kinds[s.name][0]))
        self._command_ids = {self.protocol.frame_id(j.command.frame): i for i, j in enumerate(m.joints)}
        self._safe_stop_id = self.protocol.frame_id(m.safe_stop.frame)

    @property
    def t(self) -> float:
        """Simulation time of the last completed tick (s)."""
        return self.tick * self.dt

    @property
    def frame_rates(self) -> dict[str, float]:
        """Nominal rate (Hz) of each periodic frame the simulator sends (from the DBC)."""
        return {p.name: 1.0 / (p.period_ticks * self.dt) for p in self._periodic}

    # -------------------------------------------------------------------------------- receive
    def receive_frame(self, msg, t: float | None = None) -> None:
        """Apply one received python-can Message (also usable without a bus, e.g. in tests)."""
        t = self.t if t is None else t
        if msg.is_error_frame or msg.is_remote_frame:
            self.rx_counts["ignored"] += 1
            return
        fid = msg.arbitration_id
        if not msg.is_extended_id and fid in self._command_ids:
            joint = self._command_ids[fid]
            try:
                decoded = self.protocol.decode_command(fid, bytes(msg.data))
            except RangeError:
                self.rx_counts["rejected"] += 1
                self.exo.reject_command(joint, "JOINT_LIMIT", t)
                return
            except FrameError:  # CRC, DLC or garbled
                self.rx_counts["rejected"] += 1
                self.exo.reject_command(joint, "COMMAND_CRC", t)
                return
            _name, pos, vel, mode, counter = decoded
            if counter is not None:
                last = self._cmd_counter.get(joint)
                self._cmd_counter[joint] = counter
                if last is not None and not 1 <= (counter - last) % 256 <= MAX_COUNTER_STEP:
                    self.rx_counts["rejected"] += 1
                    self.rx_counts["rejected_counter"] += 1
                    self.exo.reject_command(joint, "COMMAND_COUNTER", t)
                    return
            self.rx_counts["command"] += 1
            self.exo.command(joint, pos, vel, mode, t)
        elif not msg.is_extended_id and fid == self._safe_stop_id:
            try:
                d = self.protocol.decode(fid, bytes(msg.data))
            except FrameError:
                # A garbled stop request is still a stop request: fail safe.
                self.rx_counts["rejected"] += 1
                self.exo.reject_command(None, "COMMAND_CRC", t)
                self.exo.safe_stop(255, t)
                return
            self.rx_counts["safe_stop"] += 1
            self.exo.safe_stop(int(d.values[self.protocol.mapping.safe_stop.signal("reason")]), t)
        else:
            self.rx_counts["ignored"] += 1

    def operator_reset(self) -> None:
        """The ARM panel's operator procedure (Exoskeleton.operator_reset); command counters restart."""
        self.exo.operator_reset()
        self._cmd_counter.clear()

    def _drain_bus(self) -> None:
        if self.bus is None:
            return
        while True:
            msg = self.bus.recv(timeout=0.0)
            if msg is None:
                return
            self.receive_frame(msg)

    # -------------------------------------------------------------------------------- state
    def _compute_truth(self, t: float) -> GroundTruth:
        ws = self.wearer.state(t)
        joints = self.exo.step(t, ws.position, ws.velocity)
        pelvis = self.imu_model.state(self.wearer.clock, t)
        shoes = self.shoes.forces(self.wearer.clock, t, pelvis.com_acc_world[2])
        imu = pelvis if self.shank_imu is None else self.shank_imu.state(self.wearer, t, pelvis)
        last_hs = ws.heel_strike_time.copy()
        last_to = np.empty(2)
        for k, leg in enumerate(LEGS):
            if t >= ws.toe_off_time[k]:
                last_to[k] = ws.toe_off_time[k]
            else:
                try:
                    prev, _ = self.wearer.clock.stride_at(leg, ws.heel_strike_time[k] - 1e-9)
                    last_to[k] = prev.t_toe_off
                except ValueError:  # no earlier stride generated (cannot happen for t >= 0)
                    last_to[k] = ws.heel_strike_time[k]
        if t >= self._events_until:
            self.events.extend(self.wearer.clock.events_between(self._events_until, t + 1e-12))
            self._events_until = t + 1e-12
        return GroundTruth(t=t, subject=self.profile.name, wearer=ws, joints=joints, shoe_forces=shoes, imu=imu, pelvis=pelvis,
                           last_heel_strike=last_hs, last_toe_off=last_to, exo_mode=self.exo.state)

    # -------------------------------------------------------------------------------- encode
    def _noise(self, sd_key: str, n: int) -> np.ndarray:
        sd = self.noise_scale * self.exo.params.noise[sd_key]
        return sd * self._rng.standard_normal(n) if sd > 0 else np.zeros(n)

    def _frame_values(self, name: str, kind: str, truth: GroundTruth, cache: dict) -> dict | None:
        m = self.protocol.mapping
        sub = self._kinds[name][1]
        if kind == "encoder":
            j = self._joint_index[sub]
            ff = m.joints[j].encoder
            return {ff.signal("position"): truth.joints.measured_position[j],
                    ff.signal("velocity"): truth.joints.measured_velocity[j]}
        if kind == "torque":
            j = self._joint_index[sub]
            return {m.joints[j].torque.signal("effort"): truth.joints.measured_torque[j]}
        if kind == "imu":
            ff = m.imu[sub]
            if sub == "linear_acceleration":
                v = truth.imu.specific_force + self._noise("imu_acc_m_s2", 3)
            elif sub == "angular_velocity":
                v = truth.imu.angular_rate + self._noise("imu_gyro_rad_s", 3)
            else:
                q = truth.imu.quaternion
                return {ff.signal(a): q[i] for i, a in enumerate("wxyz")}
            return {ff.signal(a): v[i] for i, a in enumerate("xyz")}
        if kind in ("wrench_force", "wrench_torque"):
            if "wrench" not in cache:
                cache["wrench"] = self.back_sensors.wrenches(truth.pelvis.specific_force)
            forces, torques = cache["wrench"]
            i = [w.name for w in m.wrenches].index(sub)
            w = m.wrenches[i]
            if kind == "wrench_force":
                v = forces[i] + self._noise("fts_force_n", 3)
                return {w.force.signal(a): v[k] for k, a in enumerate("xyz")}
            v = torques[i] + self._noise("fts_torque_nm", 3)
            return {w.torque.signal(a): v[k] for k, a in enumerate("xyz")}
        if kind == "shoe":
            k = LEGS.index(sub)                         # shoe arrays are per leg in LEGS order
            ff = m.shoes[sub]
            f = np.maximum(0.0, truth.shoe_forces[k] * self._shoe_gain[k] + self._shoe_offset[k]
                           + self._noise("shoe_n", 2))
            return {ff.signal("heel"): f[0], ff.signal("forefoot"): f[1]}
        if kind == "status":
            ff = m.status["status"]
            vals = {ff.signal("mode"): self.exo.state,
                    ff.signal("battery_voltage"): self.exo.params.battery_voltage_v - 2e-4 * truth.t,
                    ff.signal("temperature"): round(self.exo.params.temperature_c),
                    ff.signal("command_timeouts"): self.exo.command_timeouts}
            for j, jm in enumerate(m.joints):
                vals[jm.status["enabled"]] = int(truth.joints.enabled[j])
                vals[jm.status["fault"]] = int(truth.joints.fault[j])
            return vals
        if kind == "heartbeat":
            return {m.status["heartbeat"].signal("state"): self.exo.state}
        if kind == "fault":
            return None  # handled in _fault_frame (on event + while active)
        raise AssertionError(kind)

    def _fault_frame(self, t: float, period_ticks: int) -> dict | None:
        active = self.exo.active_faults(t)
        if not active:
            self._faults_reported = set()
            return None
        new = [f for f in active if f not in self._faults_reported]
        due = self.tick % period_ticks == 0
        if not new and not due:
            return None
        if new:
            code, joint = new[0]
            self._faults_reported.add(new[0])
        else:
            code, joint = active[self._fault_rotation % len(active)]
            self._fault_rotation += 1
        self._faults_reported &= set(active)
        ff = self.protocol.mapping.status["fault"]
        return {ff.signal("code"): code, ff.signal("joint"): joint}

    def _send(self, name: str, values: dict, t: float, sent: list) -> None:
        msg = self.encoder.message(name, values, timestamp=self.time_offset + t)
        self.frame_counts[name] = self.frame_counts.get(name, 0) + 1
        sent.append(msg)
        if self.bus is not None:
            try:
                self.bus.send(msg, timeout=self.send_timeout)
            except can.CanError:
                # Full TX queue (ENOBUFS) or the interface is down: a real device's frame is
                # lost too. Counted, and the simulation keeps its schedule.
                self.tx_errors += 1

    # -------------------------------------------------------------------------------- run
    def step(self) -> list:
        """Advance one tick: receive, then compute and send the frames due. Returns them."""
        self._drain_bus()
        self.tick += 1
        t = self.t
        sent: list = []
        due = [p for p in self._periodic if self.tick % p.period_ticks == 0 or p.kind == "fault"]
        need_truth = any(p.kind != "fault" for p in due) or self.truth is None
        if need_truth:
            self.truth = self._compute_truth(t)
        cache: dict = {}
        for p in due:
            if p.name in self.muted or "*" in self.muted:
                continue
            if p.kind == "fault":
                vals = self._fault_frame(t, p.period_ticks)
            else:
                vals = self._frame_values(p.name, p.kind, self.truth, cache)
            if vals is not None:
                self._send(p.name, vals, t, sent)
        return sent

    def run_for(self, seconds: float, real_time: bool = False, rate: float = 1.0,
                on_tick: Callable[["SimCore", list], bool | None] | None = None) -> int:
        """Run `seconds` of simulated time; returns the number of ticks.

        real_time paces the ticks to the wall clock (times `rate`: 2.0 = twice as fast); the
        schedule is absolute, so a late tick is caught up and time does not drift. `on_tick`
        is called after every tick with the frames sent; returning True stops early.
        """
        n = int(round(seconds / self.dt))
        wall0, t0 = time.monotonic(), self.t
        for i in range(n):
            sent = self.step()
            if on_tick is not None and on_tick(self, sent):
                return i + 1
            if real_time:
                lag = (self.t - t0) / rate - (time.monotonic() - wall0)
                if lag > 0:
                    time.sleep(lag)
        return n
