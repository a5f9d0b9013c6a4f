"""The numpy core must run without ROS: importing any module of hexo_motion.core must not pull in
rclpy, directly or indirectly. Modules are discovered with pkgutil, so modules added later are
covered automatically.

One fresh interpreter imports the modules one after another (one start-up instead of one per
module) and records, for each, whether the import failed and whether rclpy appeared in sys.modules
with it. A module importing rclpy is blamed; one that does so after an earlier culprit is only
caught once that culprit is fixed."""
import json
import os
import pathlib
import pkgutil
import subprocess
import sys
import textwrap

import pytest

import hexo_motion.core

CORE_MODULES = ["hexo_motion.core"] + sorted(
    info.name for info in pkgutil.walk_packages(hexo_motion.core.__path__, prefix="hexo_motion.core."))

PROBE = textwrap.dedent("""
    import importlib, json, sys
    report = {}
    for name in sys.argv[1:]:
        had_rclpy = "rclpy" in sys.modules
        try:
            importlib.import_module(name)
            error = None
        except Exception as exc:
            error = f"{type(exc).__name__}: {exc}"
        report[name] = {"error": error, "brought_rclpy": not had_rclpy and "rclpy" in sys.modules}
    print(json.dumps(report))
""")


@pytest.fixture(scope="module")
def import_report():
    package_root = str(pathlib.Path(hexo_motion.__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([package_root, os.environ.get("PYTHONPATH", "")]))
    result = subprocess.run([sys.executable, "-c", PROBE, *CORE_MODULES], env=env,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_discovery_finds_the_core_modules():
    assert {"hexo_motion.core.basis", "hexo_motion.core.promp", "hexo_motion.core.promp_io",
            "hexo_motion.core.cycles"} <= set(CORE_MODULES)


def test_probe_detects_rclpy():
    """The probe itself can fail: importing rclpy (present in this venv) is reported."""
    pytest.importorskip("rclpy")
    result = subprocess.run([sys.executable, "-c", PROBE, "rclpy"], capture_output=True, text=True, timeout=120)
    assert json.loads(result.stdout.strip().splitlines()[-1])["rclpy"]["brought_rclpy"] is True


@pytest.mark.parametrize("module", CORE_MODULES)
def test_core_module_imports_without_rclpy(module, import_report):
    entry = import_report[module]
    assert entry["error"] is None, f"{module} does not import: {entry['error']}"
    assert not entry["brought_rclpy"], f"importing {module} imports rclpy"
