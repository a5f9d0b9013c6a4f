"""tools/bag_envelope_check.py (the independent MCAP reader behind the demo's "0 violations"):
it finds a commanded position step that a bag holds, by joint name, and passes a feasible walk."""
from __future__ import annotations

import importlib.util
import pathlib

import numpy as np
import pytest

pytest.importorskip("hexo_msgs.msg", reason="hexo_msgs not built/sourced (make build + source tools/env.sh)")
pytest.importorskip("mcap_ros2.decoder")

from hexo_motion.bag.writer import Rosbag2McapWriter  # noqa: E402
from hexo_msgs.msg import JointReference  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("bag_envelope_check", ROOT / "tools" / "bag_envelope_check.py")
check_tool = importlib.util.module_from_spec(spec)
spec.loader.exec_module(check_tool)

# the order of the joints in the messages is not the order of the limits in the parameter file
NAMES = ["right_knee", "left_hip", "left_knee", "right_hip"]


def _bag(folder, positions, dt=0.002):
    with Rosbag2McapWriter(folder, ros_distro="jazzy") as w:
        w.add_topic("/hexo/reference", "hexo_msgs/msg/JointReference")
        for k, q in enumerate(positions):
            t_ns = 1_000_000_000 + int(round(k * dt * 1e9))
            m = JointReference(joint_names=NAMES, position=[float(x) for x in q], velocity=[0.0] * 4)
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
            w.write_message("/hexo/reference", m, t_ns)
    return folder


def test_a_feasible_walk_passes_and_a_step_is_found_by_joint_name(tmp_path, capsys):
    limits = check_tool.load_limits(ROOT / "config" / "hexo_motion.yaml")
    t = np.arange(500) * 0.002
    smooth = np.column_stack([0.6 + 0.5 * np.sin(2 * np.pi * t)] * 4)   # peak 3.1 rad/s < every limit
    ok = check_tool.check(check_tool.mcap_files(str(_bag(tmp_path / "ok", smooth))), limits)
    assert ok["/hexo/reference"]["pairs"] == 499
    assert ok["/hexo/reference"]["velocity_violations"] == 0
    assert ok["/hexo/reference"]["worst"]["left_hip"] == pytest.approx(np.pi, rel=1e-3)
    # 7 rad/s on the knee in the FIRST column: inside the knee's 10 rad/s, a violation for a hip (6)
    steps = np.full_like(smooth, 0.3)
    steps[:, 0] = np.clip(0.2 + 7.0 * t, None, 1.5)
    res = check_tool.check(check_tool.mcap_files(str(_bag(tmp_path / "knee", steps))), limits)
    assert res["/hexo/reference"]["velocity_violations"] == 0
    assert res["/hexo/reference"]["worst"]["right_knee"] == pytest.approx(7.0, rel=1e-6)
    # the demo's old failure: a hold, then a resume moving a knee 1 rad in 2 ms
    jump = steps.copy()
    jump[300:, 0] = jump[299, 0] - 1.0
    bad = check_tool.check(check_tool.mcap_files(str(_bag(tmp_path / "jump", jump))), limits)
    assert bad["/hexo/reference"]["velocity_violations"] == 1
    assert bad["/hexo/reference"]["worst"]["right_knee"] == pytest.approx(500.0, rel=1e-6)
    assert check_tool.main([str(tmp_path / "jump")]) == 1
    assert check_tool.main([str(tmp_path / "ok")]) == 0
    assert "total violations: 0" in capsys.readouterr().out


def test_no_bag_there_is_a_clear_error(tmp_path):
    with pytest.raises(SystemExit, match="no .mcap file there"):
        check_tool.main([str(tmp_path / "missing")])
