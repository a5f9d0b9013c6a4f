"""ROS 2 shell of the CAN bridge (`ros2 run hexo_can_bridge can_bridge`, console script can_bridge).

Threads: a receive thread (BusIO.recv -> BridgeCore.handle -> publishers), a transmit thread that
ticks the command watchdog at the command frames' DBC cycle (a sleep loop is steadier than a 200 Hz
rclpy timer), and the executor (reference subscription, diagnostics timers, reset service).
All protocol knowledge is in the core; this file only converts between samples and messages.

Parameters (defaults):
  interface (socketcan), channel (vcan0)   python-can interface and channel
  dbc_path, mapping_path ("" = installed share/hexo_can_bridge/config/{hexo.dbc,can_mapping.yaml})
  stale_timeout (0.05 s)      a cyclic frame without a valid frame for longer is stale
  watchdog_timeout (0.1 s)    no valid reference for longer -> safe stop
  latch_safe_stop (false)     true: only ~/reset_safe_stop (std_srvs/Trigger) leaves the safe stop
  command_period (0.0 = DBC cycle of the command frames, s)
  diagnostics_period (1.0 s)  periodic /diagnostics; changes (stale, bus lost) are published within
                              health_check_period (0.02 s)
  rcvbuf_bytes (4194304), reopen_backoff_initial (0.05 s), reopen_backoff_max (1.0 s)
  stamp_source ("" = auto: "kernel" = the CAN frame's receive timestamp, or "ros" = the node clock
                at receive when use_sim_time is set; a simulator that stamps its frames with
                simulated time, like demo.sim_host's, keeps "kernel")
  joint_states_topic, imu_topic, shoes_topic, status_topic, reference_topic ("" = from the mapping)
"""
from __future__ import annotations

import threading
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from hexo_msgs.msg import ExoStatus, JointReference, ShoeForces
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data)
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from .bus_io import BusIO
from .core import BridgeCore
from .health import ThrottledLog
from .protocol import Protocol

RELIABLE_LATEST = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _time_msg(t: float):
    from builtin_interfaces.msg import Time

    sec = int(t)
    return Time(sec=sec, nanosec=int(round((t - sec) * 1e9)) % 1_000_000_000)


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

    def status(self, s) -> None:
        msg = ExoStatus()
        msg.header.stamp = self._stamp(s.stamp)
        msg.mode, msg.mode_name = s.mode, s.mode_name
        msg.joint_names = list(s.joint_names)
        msg.joint_enabled, msg.joint_fault = list(s.joint_enabled), list(s.joint_fault)
        msg.battery_voltage, msg.temperature = float(s.battery_voltage), float(s.temperature)
        msg.command_timeouts = int(s.command_timeouts)
        msg.heartbeat_age = -1.0 if s.heartbeat_rx is None else max(0.0, time.monotonic() - s.heartbeat_rx)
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
        stale = float(P("stale_timeout", 0.05).value)
        wd = float(P("watchdog_timeout", 0.1).value)
        latch = bool(P("latch_safe_stop", False).value)
        cmd_period = float(P("command_period", 0.0).value)
        diag_period = float(P("diagnostics_period", 1.0).value)
        check_period = float(P("health_check_period", 0.02).value)
        rcvbuf = int(P("rcvbuf_bytes", 4 << 20).value)
        b0, bmax = float(P("reopen_backoff_initial", 0.05).value), float(P("reopen_backoff_max", 1.0).value)
        self.stamp_source = P("stamp_source", "").value
        for name in ("joint_states_topic", "imu_topic", "shoes_topic", "status_topic", "reference_topic"):
            P(name, "")
        if not self.stamp_source:   # auto: frame stamps on a real bus, the node clock on sim time
            self.stamp_source = "ros" if self.get_parameter("use_sim_time").value else "kernel"
        if self.stamp_source not in ("kernel", "ros"):
            raise ValueError(f"parameter stamp_source must be 'kernel' or 'ros', got {self.stamp_source!r}")

        self.protocol = Protocol.load(dbc or None, mapping or None)
        log = self.get_logger()
        bus_log = ThrottledLog(log.warning)  # a vanished interface must not flood the log
        self.io = BusIO(self.interface, self.channel, rcvbuf_bytes=rcvbuf, backoff_initial=b0, backoff_max=bmax,
                        log=lambda key, text: bus_log("bus_" + key, text))
        self.sink = RosSink(self, self.protocol)
        self.core = BridgeCore(self.protocol, self.sink, self.io.send, stale_timeout=stale, watchdog_timeout=wd,
                               latch_safe_stop=latch, log=log.warning)
        self.sink.watchdog = self.core.watchdog
        self.command_period = cmd_period if cmd_period > 0 else self.core.watchdog.command_period
        m = self.protocol.mapping
        self.create_subscription(JointReference, self.topic("reference_topic", m.reference_topic),
                                 self._on_reference, RELIABLE_LATEST)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", RELIABLE_LATEST)
        self.create_timer(diag_period, self.publish_diagnostics)
        self.create_timer(check_period, self._check_health)
        self.create_service(Trigger, "~/reset_safe_stop", self._on_reset)
        self._last_health_key = None
        self._running = True
        self.io.open()
        self._rx = threading.Thread(target=self._rx_loop, name="can_rx", daemon=True)
        self._tx = threading.Thread(target=self._tx_loop, name="can_tx", daemon=True)
        self._rx.start()
        self._tx.start()
        log.info(f"CAN bridge on {self.interface}:{self.channel}, DBC {self.protocol.dbc_path}, "
                 f"{len(self.protocol.frames)} frames, commands every {self.command_period * 1000:.1f} ms, "
                 f"stale {stale * 1000:.0f} ms, watchdog {wd * 1000:.0f} ms")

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

    def _tx_loop(self) -> None:
        period = self.command_period
        deadline = time.monotonic()
        while self._running:
            try:
                self.core.tick()
            except Exception as exc:
                self.core.health.log("bug", f"unexpected error in command tick: {exc!r}")
            deadline += period
            delay = deadline - time.monotonic()
            if delay < -period:  # fell behind (suspended, overloaded): do not burst to catch up
                deadline = time.monotonic()
            elif delay > 0:
                time.sleep(delay)

    # ------------------------------------------------------------------ ROS callbacks
    def _on_reference(self, msg: JointReference) -> None:
        self.core.on_reference(msg.joint_names, msg.position, msg.velocity, msg.status)

    def _on_reset(self, request, response):
        self.core.watchdog.reset()
        response.success = True
        response.message = f"watchdog state {self.core.watchdog.state}"
        return response

    def _check_health(self) -> None:
        """Publish diagnostics at once when something changes (stale set, connection, safe stop)."""
        key = (tuple(self.core.health.stale_frames()), self.io.connected, self.core.watchdog.state,
               self.core.health.bus_state)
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


def main(args=None) -> None:
    rclpy.init(args=args)
    node = None
    try:
        node = CanBridgeNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    main()
