"""Static type check (mypy, configured in the repository's mypy.ini) of the ROS-free cores:
hexo_motion.core, hexo_motion.bag and the CAN bridge without its rclpy node. It fails with
mypy's report; a cold run (no .cache/mypy) takes a few seconds, a warm one well under a second."""
import importlib.util
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_cores_type_check_with_mypy():
    if importlib.util.find_spec("mypy") is None:
        pytest.skip("mypy is not installed in this interpreter (it is pinned in requirements.txt)")
    proc = subprocess.run([sys.executable, "-m", "mypy", "--config-file", str(ROOT / "mypy.ini")],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"mypy failed (exit {proc.returncode}):\n{proc.stdout}{proc.stderr}"
