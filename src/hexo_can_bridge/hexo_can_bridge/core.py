"""The bridge without ROS: received CAN frames -> sensor samples, references -> command frames.

`BridgeCore.handle(msg)` runs on the receive thread for every frame: error/remote frames and
anything the codec rejects are counted by the HealthMonitor and go no further; valid frames feed
the assemblers (see assembler.py for the joint-state rule) and the sink. The sink is any object
with the methods of `Sink`; the ROS node's sink builds and publishes messages, tests record.
Times: `stamp` handed to the sink is the frame's receive timestamp (kernel time on socketcan,
seconds since the epoch); staleness, the sensor interlocks and the watchdog use `clock` (in the
node: the node's clock, so sim time under use_sim_time).

The command path (watchdog.py) starts STOPPED: commands flow only after an accepted
`operator_reset` while valid references flow and every joint's encoder and torque frames are
fresh, and after any safe stop only after the next one. Every valid encoder/torque frame feeds
the watchdog's SensorTracker (freshness, frozen counters, measured positions); a bus reopen or a
link reported down (`set_link_up(False)`) trips LINK_LOST, bus-off trips BUS_OFF.
`sink.command_sent(CommandSample)` (optional sink method) receives what each tick put on the bus.
"""
from __future__ import annotations

import dataclasses
import math
import time
from typing import Callable, Protocol as TypingProtocol

from hexo_common.config_paths import config_file
from hexo_common.joint_limits import JointLimits

from .assembler import SetAssembler
from .health import HealthMonitor
from .protocol import FrameError, Protocol
from .watchdog import CommandWatchdog


def default_limits() -> JointLimits:
    """The joint limits of the installed (or source tree's) config/hexo_motion.yaml."""
    return JointLimits.from_params_file(config_file("hexo_can_bridge", "hexo_motion.yaml"))


@dataclasses.dataclass
class CommandSample:
    """What one tick put on the bus (hexo_msgs/JointCommand)."""

    stamp: float
    joint_names: tuple
    position: list  # rad, the envelope's output (before the DBC's quantisation)
    velocity: list  # rad/s
    mode: int
    envelope_limited: list


@dataclasses.dataclass
class JointStateSample:
    stamp: float
    name: tuple
    position: list
    velocity: list
    effort: list


@dataclasses.dataclass
class ImuSample:
    stamp: float
    linear_acceleration: tuple  # (x, y, z) m/s^2
    angular_velocity: tuple  # (x, y, z) rad/s
    orientation: tuple  # (x, y, z, w) unit quaternion (ROS order)


@dataclasses.dataclass
class WrenchSample:
    index: int  # position in mapping.wrenches
    stamp: float
    force: tuple  # (x, y, z) N
    torque: tuple  # (x, y, z) Nm


@dataclasses.dataclass
class ShoeSample:
    stamp: float
    left: tuple  # (heel N, forefoot N, stamp) ; stamp None until received
    right: tuple


@dataclasses.dataclass
class StatusSample:
    stamp: float
    mode: int = 0
    mode_name: str = ""
    joint_names: tuple = ()
    joint_enabled: list = dataclasses.field(default_factory=list)
    joint_fault: list = dataclasses.field(default_factory=list)
    battery_voltage: float = 0.0
    temperature: float = 0.0
    command_timeouts: int = 0
    heartbeat_rx: float | None = None  # monotonic
    fault_code: int = 0
    fault_name: str = ""
    fault_joint: str = ""
    fault_stamp: float = 0.0


class Sink(TypingProtocol):
    def joint_state(self, s: JointStateSample) -> None: ...
    def imu(self, s: ImuSample) -> None: ...
    def wrench(self, s: WrenchSample) -> None: ...
    def shoes(self, s: ShoeSample) -> None: ...
    def status(self, s: StatusSample) -> None: ...


#: s a sensor frame's own stamp may lie ahead of the clock and still count as "measured then"
#: (frame_stamps_on_clock): a process whose clock updates lag the frames (a simulator and the bridge
#: sharing a process on simulated time) sees fresh frames as fresh; a frame stamped further ahead
#: counts as measured at most this far after its receipt.
FUTURE_STAMP_TOLERANCE = 0.1


class BridgeCore:
    """Receive-side routing + the command watchdog, for one Protocol."""

    def __init__(self, protocol: Protocol, sink: Sink, send: Callable[[int, bytes], bool], *,
                 stale_timeout: float = 0.05, watchdog_timeout: float = 0.1, limits: JointLimits | None = None,
                 clock=time.monotonic, log: Callable[[str], None] | None = None, unknown_ids_top: int = 16,
                 frame_stamps_on_clock: bool = False, **interlocks):
        """`interlocks`: keyword arguments of CommandWatchdog (command_period, sensor_timeout,
        frozen_repeats, tracking_error_max, tracking_error_time, reference_max_age,
        reference_future_tolerance). `limits` default: default_limits().
        `frame_stamps_on_clock`: the frames' own timestamps are on the time base of `clock` (the
        kernel's receive time and the system clock; a simulator stamping simulated time and a node on
        that simulated time): a sensor frame is then fresh from its own stamp (the instant it was
        measured; never later than receipt + FUTURE_STAMP_TOLERANCE), not from when this process got
        round to it. Otherwise from the receive time on `clock`."""
        self.frame_stamps_on_clock = bool(frame_stamps_on_clock)
        self.p = protocol
        self.sink = sink
        self.clock = clock
        self.link_up = True
        self.health = HealthMonitor(protocol, stale_timeout=stale_timeout, clock=clock, log=log,
                                    unknown_ids_top=unknown_ids_top)
        self.watchdog = CommandWatchdog(protocol, send, limits if limits is not None else default_limits(),
                                        timeout=watchdog_timeout, clock=clock, log=self.health.log,
                                        link_problem=self._link_problem, on_commands=self._on_commands,
                                        **interlocks)
        sensors = self.watchdog.sensors
        m = protocol.mapping
        self._handlers: dict[str, Callable] = {}
        # joints: 2 slots per joint
        self._joint_asm = SetAssembler([(i, kind) for i in range(len(m.joints)) for kind in ("enc", "trq")])
        for i, j in enumerate(m.joints):
            self._handlers[j.encoder.frame] = self._slot_handler(
                self._joint_asm, (i, "enc"), (j.encoder.signal("position"), j.encoder.signal("velocity")),
                self._emit_joint_state, tracker=(sensors, i, "enc"))
            self._handlers[j.torque.frame] = self._slot_handler(
                self._joint_asm, (i, "trq"), (j.torque.signal("effort"),), self._emit_joint_state,
                tracker=(sensors, i, "trq"))
        # imu: 3 slots
        self._imu_asm = SetAssembler(("linear_acceleration", "angular_velocity", "orientation"))
        for slot, ff in m.imu.items():
            axes = ("x", "y", "z", "w") if slot == "orientation" else ("x", "y", "z")  # ROS quaternion order
            self._handlers[ff.frame] = self._slot_handler(self._imu_asm, slot, tuple(ff.signal(a) for a in axes),
                                                          self._emit_imu)
        # wrenches: 2 slots each
        self._wrench_asm = []
        for k, w in enumerate(m.wrenches):
            asm = SetAssembler(("force", "torque"))
            self._wrench_asm.append(asm)
            emit = (lambda k_: lambda vals, stamp: self._emit_wrench(k_, vals, stamp))(k)
            for slot in ("force", "torque"):
                ff = getattr(w, slot)
                self._handlers[ff.frame] = self._slot_handler(asm, slot, tuple(ff.signal(a) for a in "xyz"), emit)
        # shoes: published on either foot
        self._shoe = {"left": (0.0, 0.0, None), "right": (0.0, 0.0, None)}
        for side, ff in m.shoes.items():
            self._handlers[ff.frame] = (lambda side_, h, f: lambda d, stamp, now: self._on_shoe(side_, d, h, f, stamp))(
                side, ff.signal("heel"), ff.signal("forefoot"))
        # status
        st = m.status
        self._status = StatusSample(stamp=0.0, joint_names=m.joint_names,
                                    joint_enabled=[False] * len(m.joints), joint_fault=[False] * len(m.joints))
        self._handlers[st["status"].frame] = self._on_status
        self._handlers[st["heartbeat"].frame] = self._on_heartbeat
        self._handlers[st["fault"].frame] = self._on_fault
        self.frames_handled = 0
        self.published = {"joint_state": 0, "imu": 0, "wrench": 0, "shoes": 0, "status": 0, "command_sent": 0}

    # ---------------------------------------------------------------- receive path
    def handle(self, msg, now: float | None = None) -> None:
        """Process one received python-can Message. Never raises on bad input."""
        now = self.clock() if now is None else now
        self.frames_handled += 1
        if msg.is_error_frame:
            self.health.on_error_frame(msg.arbitration_id, msg.data)
            if self.health.bus_state == "bus_off":
                self.watchdog.trip("BUS_OFF", "CAN controller bus-off (error frame)")
            return
        if msg.is_remote_frame:
            self.health.on_remote_frame(msg.arbitration_id)
            return
        try:
            d = self.p.decode(msg.arbitration_id, msg.data, msg.is_extended_id)
        except FrameError as exc:
            self.health.on_reject(exc.kind, msg.arbitration_id, str(exc), msg.is_extended_id)
            return
        self.health.on_frame(d.name, d.counter, now)
        handler = self._handlers.get(d.name)
        if handler is not None:
            handler(d, msg.timestamp, now)

    def _slot_handler(self, asm: SetAssembler, slot, signals: tuple, emit, tracker=None):
        def handler(d, stamp, now):
            values = tuple(d.values[s] for s in signals)
            if tracker is not None:
                sensors, joint, kind = tracker
                sensors.on_frame(joint, kind, d.counter, self._measured_at(stamp, now),
                                 values[0] if kind == "enc" else None)
            vals = asm.update(slot, values)
            if vals is not None:
                emit(vals, stamp)
        return handler

    def _measured_at(self, stamp, now: float) -> float:
        """When a sensor frame's value was measured, on the clock of the interlocks (see __init__)."""
        if self.frame_stamps_on_clock and isinstance(stamp, float) and math.isfinite(stamp):
            return min(stamp, now + FUTURE_STAMP_TOLERANCE)
        return now

    def _emit_joint_state(self, vals, stamp) -> None:
        n = len(vals) // 2
        pos = [vals[2 * i][0] for i in range(n)]
        vel = [vals[2 * i][1] for i in range(n)]
        eff = [vals[2 * i + 1][0] for i in range(n)]
        self.published["joint_state"] += 1
        self.sink.joint_state(JointStateSample(stamp, self.p.mapping.joint_names, pos, vel, eff))

    def _emit_imu(self, vals, stamp) -> None:
        self.published["imu"] += 1
        self.sink.imu(ImuSample(stamp, vals[0], vals[1], vals[2]))

    def _emit_wrench(self, k, vals, stamp) -> None:
        self.published["wrench"] += 1
        self.sink.wrench(WrenchSample(k, stamp, vals[0], vals[1]))

    def _on_shoe(self, side, d, heel_sig, fore_sig, stamp) -> None:
        self._shoe[side] = (d.values[heel_sig], d.values[fore_sig], stamp)
        self.published["shoes"] += 1
        self.sink.shoes(ShoeSample(stamp, self._shoe["left"], self._shoe["right"]))

    def _on_status(self, d, stamp, now) -> None:
        m, st, s = self.p.mapping, self.p.mapping.status["status"], self._status
        v = d.values
        s.mode = int(v[st.signal("mode")])
        s.mode_name = self.p.choice_name(st.frame, st.signal("mode"), s.mode)
        s.joint_enabled = [bool(v[j.status["enabled"]]) for j in m.joints]
        s.joint_fault = [bool(v[j.status["fault"]]) for j in m.joints]
        s.battery_voltage = float(v[st.signal("battery_voltage")])
        s.temperature = float(v[st.signal("temperature")])
        s.command_timeouts = int(v[st.signal("command_timeouts")])
        self.watchdog.drives_tracking = s.mode_name == "ASSIST"
        self._publish_status(stamp)

    def _on_heartbeat(self, d, stamp, now) -> None:
        self._status.heartbeat_rx = now
        self._publish_status(stamp)

    def _on_fault(self, d, stamp, now) -> None:
        f, s = self.p.mapping.status["fault"], self._status
        s.fault_code = int(d.values[f.signal("code")])
        s.fault_name = self.p.choice_name(f.frame, f.signal("code"), s.fault_code) if s.fault_code else ""
        joint = int(d.values[f.signal("joint")])
        names = self.p.mapping.joint_names
        s.fault_joint = names[joint] if 0 <= joint < len(names) else ""
        s.fault_stamp = stamp
        self._publish_status(stamp)

    def _publish_status(self, stamp) -> None:
        self._status.stamp = stamp
        self.published["status"] += 1
        self.sink.status(dataclasses.replace(self._status, joint_enabled=list(self._status.joint_enabled),
                                             joint_fault=list(self._status.joint_fault)))

    def on_reopen(self) -> None:
        """After the bus was reopened: drop partial sets and counter history; the link was lost."""
        for asm in [self._joint_asm, self._imu_asm, *self._wrench_asm]:
            asm.reset()
        self.health.reset_counters_after_reopen()
        self.watchdog.sensors.forget_counters()
        self.watchdog.trip("LINK_LOST", "CAN interface reopened (it was lost)")

    def set_link_up(self, up: bool) -> None:
        """The node's view of the interface (BusIO.connected); down trips LINK_LOST."""
        if self.link_up and not up:
            self.watchdog.trip("LINK_LOST", "CAN interface down")
        self.link_up = bool(up)

    def _link_problem(self):
        if not self.link_up:
            return "LINK_LOST", "CAN interface down"
        if self.health.bus_state == "bus_off":
            return "BUS_OFF", "CAN controller bus-off"
        return None

    # ---------------------------------------------------------------- command path
    def on_reference(self, joint_names, position, velocity, status, now: float | None = None,
                     stamp: float | None = None) -> bool:
        return self.watchdog.on_reference(joint_names, position, velocity, status, now, stamp)

    def tick(self, now: float | None = None) -> str:
        return self.watchdog.tick(now)

    def operator_reset(self, now: float | None = None, who: str = "") -> tuple[bool, str]:
        return self.watchdog.operator_reset(now, who)

    def _on_commands(self, now, names, position, velocity, mode, limited) -> None:
        fn = getattr(self.sink, "command_sent", None)
        if fn is None:
            return
        self.published["command_sent"] += 1
        fn(CommandSample(now, tuple(names), [float(x) for x in position], [float(x) for x in velocity],
                         int(mode), [bool(x) for x in limited]))

    def diagnostics(self, bus_info: dict | None = None, now: float | None = None):
        """DiagStatus list: bus, per frame, and the command path."""
        from .health import ERROR, OK, WARN, DiagStatus

        now = self.clock() if now is None else now
        out = self.health.diagnostics(now, bus_info)
        w = self.watchdog.summary()
        level = ERROR if w["state"] == "SAFE_STOP" else (
            WARN if w["invalid_references"] or w["unauthenticated_references"] else OK)
        text = {"SAFE_STOP": f"safe stop: {w['safe_stop_reason']} (until an operator reset)",
                "ACTIVE": "sending commands"}[w["state"]]
        out.append(DiagStatus(level=level, name="hexo_can_bridge: commands", message=text,
                              values=[(k, str(v)) for k, v in w.items()] +
                                     [(f"published_{k}", str(v)) for k, v in self.published.items()] +
                                     [("joint_set_overwrites", str(self._joint_asm.overwrites))]))
        return out
