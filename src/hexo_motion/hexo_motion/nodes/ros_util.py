"""Small helpers the hexo_motion nodes share: the clock in seconds and a one-status diagnostic.

The shared vocabulary lives in hexo_common: QoS profiles (hexo_common.qos), time conversion
(hexo_common.timeconv.to_sec / to_stamp), config files (hexo_common.config_paths.config_file), the
node main (hexo_common.node_main.run_node) and parameters (hexo_common.parameters).
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue


def now_sec(node) -> float:
    return node.get_clock().now().nanoseconds * 1e-9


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

