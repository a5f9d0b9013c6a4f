"""DDS between two processes of the vcan group uses the shared-memory transport only.

The bridge and simulator tests run nodes as separate processes next to pytest (inside the VM
under `make test`). FASTDDS_BUILTIN_TRANSPORTS=SHM needs a writable /dev/shm (a tmpfs in the
virtme-ng guest); this checks that a message crosses processes with only SHM enabled, so a
failure here points at the transport, not at the bridge.
"""
from __future__ import annotations

import os
import sys
import textwrap
import time

import vcanutil

PUBLISHER = textwrap.dedent("""
    import sys, time
    import rclpy
    from std_msgs.msg import String
    rclpy.init()
    node = rclpy.create_node("vcan_shm_talker")
    pub = node.create_publisher(String, "vcan_shm_check", 10)
    deadline = time.monotonic() + float(sys.argv[1])
    while time.monotonic() < deadline:
        pub.publish(String(data="hello over shm"))
        rclpy.spin_once(node, timeout_sec=0.1)
    node.destroy_node()
    rclpy.shutdown()
""")


def test_shm_only_dds_crosses_processes(spawn):
    assert os.environ["FASTDDS_BUILTIN_TRANSPORTS"] == "SHM"
    assert os.access("/dev/shm", os.W_OK), "/dev/shm must be writable for the SHM transport"
    import rclpy
    from std_msgs.msg import String

    wait = 60.0 * vcanutil.timeout_scale()
    talker = spawn([sys.executable, "-c", PUBLISHER, str(wait)], name="shm_talker")
    rclpy.init()
    try:
        node = rclpy.create_node("vcan_shm_listener")
        got = []
        node.create_subscription(String, "vcan_shm_check", lambda m: got.append(m.data), 10)
        deadline = time.monotonic() + wait
        while not got and time.monotonic() < deadline and talker.poll() is None:
            rclpy.spin_once(node, timeout_sec=0.1)
        node.destroy_node()
    finally:
        rclpy.shutdown()
    assert got, (f"no message over SHM-only DDS (talker exit {talker.poll()}, "
                 f"log {talker.log_path}: {talker.log_path.read_text()[-2000:]})")
    assert got[0] == "hello over shm"
