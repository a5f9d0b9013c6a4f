"""read_walk drops a joint sample exactly as the live adapter does: a stamp not after the newest
one kept so far (repeated or out of order), in arrival order; later samples are kept."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("hexo_msgs.msg", reason="hexo_msgs not built/sourced (make build + source tools/env.sh)")

from sensor_msgs.msg import JointState  # noqa: E402

from hexo_motion.bag.writer import Rosbag2McapWriter  # noqa: E402
from hexo_common.topics import JOINT_STATES  # noqa: E402
from hexo_motion.offline.segmentation import JOINT_NAMES, read_walk  # noqa: E402


def test_repeated_and_late_stamps_are_dropped_against_the_newest_kept(tmp_path):
    stamps = [1.0, 1.3, 1.2, 1.25, 1.3, 1.4, 1.35, 1.5]      # arrival order
    with Rosbag2McapWriter(tmp_path / "walk", ros_distro="jazzy") as w:
        w.add_topic(JOINT_STATES, "sensor_msgs/msg/JointState")
        for k, t in enumerate(stamps):
            m = JointState(name=list(JOINT_NAMES), position=[float(k)] * len(JOINT_NAMES),
                           velocity=[], effort=[])
            m.header.stamp.sec, m.header.stamp.nanosec = int(t), int(round((t - int(t)) * 1e9))
            w.write_message(JOINT_STATES, m, 1_000_000_000 + k * 1_000_000)
    walk = read_walk(tmp_path / "walk")
    # 1.2 and 1.25 come after 1.3 (dropped, although 1.25 > 1.2); the second 1.3 repeats; 1.35 is late
    np.testing.assert_allclose(walk.joint_time, [1.0, 1.3, 1.4, 1.5])
    np.testing.assert_array_equal(walk.positions[:, 0], [0, 1, 5, 7])      # the first arrival of each kept stamp
