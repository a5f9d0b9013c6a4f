"""What `ros2 run <pkg> <exe>` needs on a real Jazzy install, proven for every console script:
ament_index_python finds the package prefix through the ament index marker, and
<prefix>/lib/<pkg>/<exe> exists and is executable and its entry point imports."""
import importlib
import importlib.metadata
import os
import pathlib

import pytest
from ament_index_python.packages import get_package_prefix, get_package_share_directory

PACKAGES = ["hexo_motion", "hexo_can_bridge", "hexo_sim_node"]


def _console_scripts(pkg):
    dist = importlib.metadata.distribution(pkg)
    return [ep for ep in dist.entry_points if ep.group == "console_scripts"]


@pytest.mark.parametrize("pkg", PACKAGES + ["hexo_msgs"])
def test_package_is_in_the_ament_index(pkg):
    prefix = pathlib.Path(get_package_prefix(pkg))
    marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / pkg
    assert marker.is_file(), f"ament index marker missing: {marker}"
    assert (pathlib.Path(get_package_share_directory(pkg)) / "package.xml").is_file()


@pytest.mark.parametrize("pkg", PACKAGES)
def test_every_console_script_is_where_ros2_run_looks(pkg):
    prefix = pathlib.Path(get_package_prefix(pkg))
    scripts = _console_scripts(pkg)
    for ep in scripts:
        exe = prefix / "lib" / pkg / ep.name
        assert exe.is_file(), f"`ros2 run {pkg} {ep.name}` would fail: {exe} missing"
        assert os.access(exe, os.X_OK), f"{exe} is not executable"
        module = importlib.import_module(ep.value.split(":")[0])
        assert callable(getattr(module, ep.value.split(":")[1])), f"{ep.value} is not callable"


def test_the_workspace_declares_its_nodes():
    names = {ep.name for pkg in PACKAGES for ep in _console_scripts(pkg)}
    assert "hexo-bench" in names


def test_config_is_installed_with_the_packages():
    share = pathlib.Path(get_package_share_directory("hexo_motion")) / "config"
    repo_config = pathlib.Path(__file__).resolve().parents[2] / "config"
    expected = sorted(p.name for p in repo_config.iterdir() if p.is_file())
    assert sorted(p.name for p in share.iterdir()) == expected
