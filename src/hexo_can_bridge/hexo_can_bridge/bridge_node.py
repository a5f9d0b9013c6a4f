"""ROS 2 shell of the CAN bridge (`ros2 run hexo_can_bridge can_bridge`, console script can_bridge).

Threads: a receive thread (BusIO.recv -> BridgeCore.handle -> publishers), a transmit thread that
ticks the command path once per command period on the NODE's clock (a sleep loop is steadier than
a 200 Hz rclpy timer; under use_sim_time a tick happens once the node clock advanced a period), and
the executor (reference subscription, diagnostics timers, operator reset service).
All protocol knowledge is in the core; this file only converts between samples and messages.

Safety contract (details in watchdog.py): the bridge STARTS STOPPED (safe-stop frames, reason
STARTUP) and commands only after an accepted operator reset, while signed valid references flow and
the encoder and torque frames of every joint are fresh; after ANY safe stop it stays stopped until
the next accepted operator reset. The reset is the service `~/operator_reset`
(hexo_msgs/srv/OperatorReset, e.g. /can_bridge/operator_reset): the request must be signed with
the deployment key (hexo_common.ros_signing.sign_message with LINK_OPERATOR); unsigned, forged and
replayed requests are refused and counted, and a signed reset is refused, with the reason in
`message`, while a cause persists (stale/frozen sensors, no valid reference, link down, bus-off).
/hexo/reference messages are verified before anything else (unsigned, forged, replayed, stale or
future signatures are rejected and counted per reason in /diagnostics). Every command tick that
sent frames publishes them on /hexo/command_sent (hexo_msgs/JointCommand).

Parameters (defaults):
  interface (socketcan), channel (vcan0)   python-can interface and channel
  dbc_path, mapping_path ("" = installed share/hexo_can_bridge/config/{hexo.dbc,can_mapping.yaml})
  key_file ("" = $HEXO_KEY_FILE or ~/.config/hexo/command.key)   the command signing key (hexo-keygen);
                              absent or group/world readable -> the bridge refuses to start
  joint_limits.<joint>.{position_min,position_max,velocity_max,acceleration_max} (read-only; defaults
                              from the installed share/hexo_can_bridge/config/hexo_motion.yaml, so
                              `--params-file config/hexo_motion.yaml` overrides them); limits wider than
                              the DBC range of the joint's command signal -> the bridge refuses to start
  stale_timeout (0.05 s)      diagnostics: a cyclic frame without a valid frame for longer is stale
  watchdog_timeout (0.1 s)    no valid reference for longer -> safe stop
  sensor_timeout (0.01 s)     an encoder/torque frame of a joint older -> safe stop SENSOR_STALE (checked
                              every 5 ms tick: last frame -> safe-stop frame <= 15 ms at the 2 ms cycle)
  frozen_repeats (3)          that many consecutive repeats of a sensor frame's counter -> SENSOR_FROZEN
  tracking_error_max (0.5 rad), tracking_error_time (0.2 s)   |commanded - measured| above the bound
                              for longer than the time -> TRACKING_ERROR
  reference_max_age (0.1 s)   references stamped longer ago are rejected (stale_stamp), and the most a
                              reference is extrapolated by its velocity
  reference_future_tolerance (0.05 s)  references stamped further in the future are rejected (future_stamp)
  signature_max_age (1.0 s), signature_future_tolerance (0.5 s)  of the signature timestamps (wall clock)
  command_period (0.0 = DBC cycle of the command frames, s): tick period = the envelope's dt
  diagnostics_period (1.0 s)  periodic /diagnostics; changes (stale, bus lost, safe stop) are
                              published within health_check_period (0.02 s)
  unknown_ids_top (16)        unknown CAN IDs listed in diagnostics (the rest as "others")
  rcvbuf_bytes (4194304), reopen_backoff_initial (0.05 s), reopen_backoff_max (1.0 s)
  stamp_source ("" = auto: "kernel" = the CAN frame's receive timestamp, or "ros" = the node clock
                at receive when use_sim_time is set; a simulator that stamps its frames with
                simulated time, like demo.sim_host's, keeps "kernel")
  joint_states_topic, imu_topic, shoes_topic, status_topic, reference_topic,
  command_sent_topic (/hexo/command_sent)   ("" = from the mapping)
Time: every age check (watchdog, stale frames, interlocks, reference age) runs on the node's clock;
a backward jump of it (rclpy jump callback, or seen by a tick) -> safe stop CLOCK_JUMP, logged.
"""
from __future__ import annotations

import sys
import threading
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from hexo_msgs.msg import ExoStatus, JointCommand, JointReference, ShoeForces
from hexo_msgs.srv import OperatorReset
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data)
from sensor_msgs.msg import Imu, JointState

from hexo_common.joint_limits import JointLimitsError
from hexo_common.ros_limits import declare_joint_limits
from hexo_common.ros_signing import SigningKeyError, verifier_from_node
from hexo_common.timeconv import seconds_to_sec_nanosec

from .bus_io import BusIO
from .core import BridgeCore
from .health import ThrottledLog
from .mapping import MappingError
from .protocol import Protocol

RELIABLE_LATEST = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _time_msg(t: float):
    from builtin_interfaces.msg import Time

    sec, nanosec = seconds_to_sec_nanosec(t)          # carries at the second boundary
    return Time(sec=sec, nanosec=nanosec)


class RosSink:
    """Core samples -> ROS messages on the node's publishers."""

    def __init__(self, node: "CanBridgeNode", protocol: Protocol):
        self.node = node
        m = protocol.mapping
        topic = node.topic
        self.js_pub = node.create_publisher(JointState, topic("joint_states_topic", m.joint_state_topic),
                                            qos_profile_sensor_data)
        self.imu_pub = node.create_publisher(Imu, topic("imu_topic", m.imu_topic), qos_profile_sensor_data)
        self.wrench_pubs = [node.create_publisher(WrenchStamped, w.topic, qos_profile_sensor_data) for w in m.wrenches]
        self.wrench_frames = [w.frame_id for w in m.wrenches]
        self.shoe_pub = node.create_publisher(ShoeForces, topic("shoes_topic", m.shoes_topic), qos_profile_sensor_data)
        self.status_pub = node.create_publisher(ExoStatus, topic("status_topic", m.status_topic), STATUS_QOS)
        self.cmd_pub = node.create_publisher(JointCommand, topic("command_sent_topic", "/hexo/command_sent"),
                                             RELIABLE_LATEST)
        self.js_frame, self.imu_frame, self.shoe_frame = m.joint_state_frame_id, m.imu_frame_id, m.shoes_frame_id
        self.watchdog = None  # set by the node (safe-stop state goes into ExoStatus)

    def _stamp(self, t: float):
        return self.node.stamp(t)

    def joint_state(self, s) -> None:
        msg = JointState()
        msg.header.stamp = self._stamp(s.stamp)
        msg.header.frame_id = self.js_frame
        msg.name = list(s.name)
        msg.position, msg.velocity, msg.effort = s.position, s.velocity, s.effort
        self.js_pub.publish(msg)

    def imu(self, s) -> None:
        msg = Imu()
        msg.header.stamp = self._stamp(s.stamp)
        msg.header.frame_id = self.imu_frame
        a, g, q = s.linear_acceleration, s.angular_velocity, s.orientation
        msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = a
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = g
        msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = q
        # covariances unknown: REP-145 says all zeros = unknown (not -1, which would mean "absent")
        self.imu_pub.publish(msg)

    def wrench(self, s) -> None:
        msg = WrenchStamped()
        msg.header.stamp = self._stamp(s.stamp)
        msg.header.frame_id = self.wrench_frames[s.index]
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = s.force
        msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = s.torque
        self.wrench_pubs[s.index].publish(msg)

    def shoes(self, s) -> None:
        msg = ShoeForces()
        msg.header.stamp = self._stamp(s.stamp)
        msg.header.frame_id = self.shoe_frame
        msg.left_heel, msg.left_forefoot = float(s.left[0]), float(s.left[1])
        msg.right_heel, msg.right_forefoot = float(s.right[0]), float(s.right[1])
        if s.left[2] is not None:
            msg.left_stamp = self._stamp(s.left[2])
        if s.right[2] is not None:
            msg.right_stamp = self._stamp(s.right[2])
        self.shoe_pub.publish(msg)

    def command_sent(self, s) -> None:
        msg = JointCommand()
        msg.header.stamp = self.node.node_time_msg(s.stamp)
        msg.joint_names = list(s.joint_names)
        msg.position, msg.velocity = list(s.position), list(s.velocity)
        msg.mode = int(s.mode)
        msg.envelope_limited = list(s.envelope_limited)
        self.cmd_pub.publish(msg)

    def status(self, s) -> None:
        msg = ExoStatus()
        msg.header.stamp = self._stamp(s.stamp)
        msg.mode, msg.mode_name = s.mode, s.mode_name
        msg.joint_names = list(s.joint_names)
        msg.joint_enabled, msg.joint_fault = list(s.joint_enabled), list(s.joint_fault)
        msg.battery_voltage, msg.temperature = float(s.battery_voltage), float(s.temperature)
        msg.command_timeouts = int(s.command_timeouts)
        msg.heartbeat_age = -1.0 if s.heartbeat_rx is None else max(0.0, self.node.now_s() - s.heartbeat_rx)
        msg.fault_code, msg.fault_name, msg.fault_joint = s.fault_code, s.fault_name, s.fault_joint
        if s.fault_stamp:
            msg.fault_stamp = self._stamp(s.fault_stamp)
        if self.watchdog is not None:
            msg.safe_stop_active = self.watchdog.state == "SAFE_STOP"
            msg.safe_stop_reason = self.watchdog.safe_stop_reason
        self.status_pub.publish(msg)


class CanBridgeNode(Node):
    def __init__(self, **kwargs):
        super().__init__("can_bridge", **kwargs)
        P = self.declare_parameter
        self.interface = P("interface", "socketcan").value
        self.channel = P("channel", "vcan0").value
        dbc, mapping = P("dbc_path", "").value, P("mapping_path", "").value
        num = lambda name, default: float(P(name, default, ParameterDescriptor(dynamic_typing=True)).value)
        stale = num("stale_timeout", 0.05)
        wd = num("watchdog_timeout", 0.1)
        interlocks = dict(sensor_timeout=num("sensor_timeout", 0.01),
                          frozen_repeats=int(num("frozen_repeats", 3)),
                          tracking_error_max=num("tracking_error_max", 0.5),
                          tracking_error_time=num("tracking_error_time", 0.2),
                          reference_max_age=num("reference_max_age", 0.1),
                          reference_future_tolerance=num("reference_future_tolerance", 0.05))
        sig_age, sig_future = num("signature_max_age", 1.0), num("signature_future_tolerance", 0.5)
        cmd_period = num("command_period", 0.0)
        diag_period = num("diagnostics_period", 1.0)
        check_period = num("health_check_period", 0.02)
        top = int(num("unknown_ids_top", 16))
        rcvbuf = int(P("rcvbuf_bytes", 4 << 20).value)
        b0, bmax = num("reopen_backoff_initial", 0.05), num("reopen_backoff_max", 1.0)
        self.stamp_source = P("stamp_source", "").value
        for name in ("joint_states_topic", "imu_topic", "shoes_topic", "status_topic", "reference_topic",
                     "command_sent_topic"):
            P(name, "")
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        if not self.stamp_source:   # auto: frame stamps on a real bus, the node clock on sim time
            self.stamp_source = "ros" if self.sim_time else "kernel"
        if self.stamp_source not in ("kernel", "ros"):
            raise ValueError(f"parameter stamp_source must be 'kernel' or 'ros', got {self.stamp_source!r}")

        self.protocol = Protocol.load(dbc or None, mapping or None)
        m = self.protocol.mapping
        limits = declare_joint_limits(self, m.joint_names, "hexo_can_bridge")
        # Authentication first: no key, no bridge (SigningKeyError names the parameter and hexo-keygen).
        self.ref_verifier = verifier_from_node(self, max_age=sig_age, future_tolerance=sig_future)
        self.reset_verifier = verifier_from_node(self, max_age=sig_age, future_tolerance=sig_future)
        log = self.get_logger()
        bus_log = ThrottledLog(log.warning)  # a vanished interface must not flood the log
        self.io = BusIO(self.interface, self.channel, rcvbuf_bytes=rcvbuf, backoff_initial=b0, backoff_max=bmax,
                        log=lambda key, text: bus_log("bus_" + key, text))
        self.sink = RosSink(self, self.protocol)
        self.core = BridgeCore(self.protocol, self.sink, self.io.send, stale_timeout=stale, watchdog_timeout=wd,
                               limits=limits, clock=self.now_s, log=log.warning, unknown_ids_top=top,
                               command_period=cmd_period if cmd_period > 0 else None,
                               # a simulator that stamps its frames with the simulated time this node
                               # runs on (demo.sim_host): sensor freshness from the frames' stamps. On a
                               # real bus: from the receive time on the node clock.
                               frame_stamps_on_clock=self.sim_time and self.stamp_source == "kernel", **interlocks)
        self.sink.watchdog = self.core.watchdog
        self.command_period = self.core.watchdog.command_period
        self.create_subscription(JointReference, self.topic("reference_topic", m.reference_topic),
                                 self._on_reference, RELIABLE_LATEST)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", RELIABLE_LATEST)
        self.create_timer(diag_period, self.publish_diagnostics)
        self.create_timer(check_period, self._check_health)
        self.create_service(OperatorReset, "~/operator_reset", self._on_reset)
        # A backward jump of the node clock (sim reset, bag loop): safe stop CLOCK_JUMP.
        self._jump_handle = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1), on_clock_change=False),
            post_callback=self._on_clock_jump)
        self._last_health_key = None
        self._running = True
        self.io.open()
        self._rx = threading.Thread(target=self._rx_loop, name="can_rx", daemon=True)
        self._tx = threading.Thread(target=self._tx_loop, name="can_tx", daemon=True)
        self._rx.start()
        self._tx.start()
        il = ", ".join(f"{k} {v}" for k, v in interlocks.items())
        log.info(f"CAN bridge on {self.interface}:{self.channel}, DBC {self.protocol.dbc_path}, "
                 f"{len(self.protocol.frames)} frames, commands every {self.command_period * 1000:.1f} ms, "
                 f"stale {stale * 1000:.0f} ms, watchdog {wd * 1000:.0f} ms, {il}; limits "
                 f"{limits.to_mapping()}; STOPPED until an operator reset (~/operator_reset, signed)")

    def now_s(self) -> float:
        """The node clock in seconds (sim time under use_sim_time): the time base of every age check."""
        return self.get_clock().now().nanoseconds * 1e-9

    def node_time_msg(self, t: float):
        return _time_msg(t)

    def topic(self, param: str, default: str) -> str:
        value = self.get_parameter(param).value if self.has_parameter(param) else ""
        return value or default

    def stamp(self, t: float):
        if self.stamp_source == "ros":
            return self.get_clock().now().to_msg()
        return _time_msg(t)

    # ------------------------------------------------------------------ threads
    def _rx_loop(self) -> None:
        opens = self.io.open_count
        while self._running:
            msg = self.io.recv(0.05)
            if self.io.open_count != opens:
                opens = self.io.open_count
                self.core.on_reopen()
            if msg is not None:
                try:
                    self.core.handle(msg)
                except Exception as exc:  # a bug must not kill the receive thread
                    self.core.health.log("bug", f"unexpected error handling {msg}: {exc!r}")

    def _tick(self) -> None:
        try:
            self.core.set_link_up(self.io.connected)
            self.core.tick(self.now_s())
        except Exception as exc:
            self.core.health.log("bug", f"unexpected error in command tick: {exc!r}")

    def _tx_loop(self) -> None:
        period = self.command_period
        if self.sim_time:
            # Ticks follow the node clock: one whenever it advanced a period (a frozen clock: none).
            last = None
            while self._running:
                now = self.now_s()
                if last is None or now - last >= period * 0.999 or now < last:
                    last = now
                    self._tick()
                time.sleep(period / 2.0)
            return
        deadline = time.monotonic()
        while self._running:
            self._tick()
            deadline += period
            delay = deadline - time.monotonic()
            if delay < -period:  # fell behind (suspended, overloaded): do not burst to catch up
                deadline = time.monotonic()
            elif delay > 0:
                time.sleep(delay)

    # ------------------------------------------------------------------ ROS callbacks
    def _on_reference(self, msg: JointReference) -> None:
        try:
            reason = self.ref_verifier.check(msg)
            if reason is not None:  # before anything else: an unauthenticated reference changes nothing
                self.core.watchdog.reject_unauthenticated(reason)
                return
            st = msg.header.stamp
            self.core.on_reference(msg.joint_names, msg.position, msg.velocity, msg.status, now=self.now_s(),
                                   stamp=st.sec + st.nanosec * 1e-9)
        except Exception as exc:  # never let a message end the node
            self.core.health.log("bug", f"unexpected error handling a reference: {exc!r}")

    def _on_reset(self, request, response):
        try:
            reason = self.reset_verifier.check(request)
        except Exception as exc:
            reason = f"error {type(exc).__name__}"
        who = str(request.reason)[:200] if isinstance(request.reason, str) else ""
        if reason is not None:
            self.core.watchdog.refuse_reset(reason)
            response.success = False
            response.message = f"operator reset refused: signature {reason}"
            self.get_logger().warning(f"{response.message} (reason text {who!r})")
            return response
        ok, text = self.core.operator_reset(self.now_s(), who)
        response.success, response.message = ok, text  # (the core logs it)
        return response

    def _on_clock_jump(self, jump) -> None:
        delta = jump.delta.nanoseconds * 1e-9
        if delta < 0:
            self.get_logger().error(f"node clock jumped back by {-delta:.3f} s: safe stop CLOCK_JUMP")
            self.core.watchdog.clock_jumped(delta)

    def _check_health(self) -> None:
        """Publish diagnostics at once when something changes (stale set, connection, safe stop)."""
        key = (tuple(self.core.health.stale_frames()), self.io.connected, self.core.watchdog.state,
               self.core.watchdog.safe_stop_reason, self.core.health.bus_state)
        if key != self._last_health_key:
            self._last_health_key = key
            self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        for d in self.core.diagnostics(self.io.info()):
            arr.status.append(DiagnosticStatus(level=bytes([d.level]), name=d.name, message=d.message,
                                               hardware_id=d.hardware_id,
                                               values=[KeyValue(key=k, value=v) for k, v in d.values]))
        self.diag_pub.publish(arr)

    def close(self) -> None:
        """Stop the threads, command the safe stop, release the bus."""
        self._running = False
        for t in (self._tx, self._rx):
            t.join(timeout=1.0)
        self.core.watchdog.shutdown()
        self.io.close()


def main(args=None) -> int:
    rclpy.init(args=args)
    node = None
    try:
        try:
            node = CanBridgeNode()
        except (SigningKeyError, JointLimitsError, MappingError, ValueError) as err:
            print(f"[can_bridge] error: {err}", file=sys.stderr, flush=True)
            return 2
        try:
            rclpy.spin(node)
        except RuntimeError:
            if rclpy.ok():
                raise  # (a take interrupted by the shutdown signal is not an error)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
