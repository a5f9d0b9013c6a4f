"""Small helpers the hexo_motion nodes share: time conversion, node main loop, config paths."""
from __future__ import annotations

import os
import signal
import sys

import rclpy
import rclpy.executors
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from hexo_common.timeconv import seconds_to_sec_nanosec


def sensor_qos(depth: int = 500) -> QoSProfile:
    """Best effort like qos_profile_sensor_data (so it matches the bridge's sensor publishers),
    but with a deep queue: a consumer that needs EVERY sample of a cycle (phase detection, the
    adapter's cycle buffer) must not lose a burst while its callback is busy with an update."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def to_sec(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def to_stamp(seconds: float) -> Time:
    sec, nanosec = seconds_to_sec_nanosec(seconds)      # carries at the second boundary
    return Time(sec=sec, nanosec=nanosec)


def now_sec(node) -> float:
    return node.get_clock().now().nanoseconds * 1e-9


def installed_config(package: str, name: str) -> str:
    """Path of a file of the top-level config/ folder as installed in share/<package>/config."""
    from ament_index_python.packages import get_package_share_directory
    return os.path.join(get_package_share_directory(package), "config", name)


def diagnostic(node, name: str, level, message: str, values: dict) -> DiagnosticArray:
    """A one-status DiagnosticArray; `level` is DiagnosticStatus.OK/WARN/ERROR (bytes) or an int."""
    level = level if isinstance(level, bytes) else bytes([int(level)])
    arr = DiagnosticArray()
    arr.header.stamp = node.get_clock().now().to_msg()
    status = DiagnosticStatus(level=level, name=name, message=message,
                              hardware_id=node.get_fully_qualified_name())
    status.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    arr.status = [status]
    return arr


def spin_node(factory, args=None) -> int:
    """Create the node, spin until Ctrl-C/SIGTERM, then call its `close()` if any. Returns exit code.

    SIGTERM is turned into a clean shutdown so persisted state and files are finalised."""
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
    except (ValueError, OSError) as err:
        print(f"[error] {err}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        close = getattr(node, "close", None)
        if close:
            close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
