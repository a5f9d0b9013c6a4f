"""The numpy core must run without ROS: importing any module of hexo_motion.core (each in a fresh
interpreter) must not pull in rclpy, directly or indirectly. Modules are discovered with pkgutil,
so modules added later are covered automatically."""
import os
import pathlib
import pkgutil
import subprocess
import sys

import pytest

import hexo_motion.core

CORE_MODULES = ["hexo_motion.core"] + sorted(
    info.name for info in pkgutil.walk_packages(hexo_motion.core.__path__, prefix="hexo_motion.core."))


def test_discovery_finds_the_core_modules():
    assert {"hexo_motion.core.basis", "hexo_motion.core.promp", "hexo_motion.core.promp_io",
            "hexo_motion.core.cycles"} <= set(CORE_MODULES)


@pytest.mark.parametrize("module", CORE_MODULES)
def test_importing_core_module_does_not_import_rclpy(module):
    package_root = str(pathlib.Path(hexo_motion.__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([package_root, os.environ.get("PYTHONPATH", "")]))
    code = (f"import sys, {module}; "
            "bad = sorted(m for m in sys.modules if m == 'rclpy' or m.startswith('rclpy.')); "
            "assert not bad, 'imports ' + ', '.join(bad)")
    result = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, f"{module}: {result.stderr.strip().splitlines()[-1:]}"
