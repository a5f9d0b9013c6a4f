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
    for expected in ("hexo-bench", "promp_generator", "pibb_adapter", "gait_phase", "recorder",
                     "bag_player", "can_bridge", "sim"):
        assert expected in names, f"console script {expected} is not declared"


def test_config_is_installed_with_the_packages():
    share = pathlib.Path(get_package_share_directory("hexo_motion")) / "config"
    repo_config = pathlib.Path(__file__).resolve().parents[2] / "config"
    expected = sorted(str(p.relative_to(repo_config)) for p in repo_config.rglob("*") if p.is_file())
    assert sorted(str(p.relative_to(share)) for p in share.rglob("*") if p.is_file()) == expected


def test_launch_file_starts_only_installed_executables():
    """The launch file is for real Jazzy installs (launch_ros is not installable here): parse it and
    check every Node(package=..., executable=...) is where `ros2 launch` will look."""
    import ast
    share = pathlib.Path(get_package_share_directory("hexo_motion"))
    launch_file = share / "launch" / "hexo_graph.launch.py"
    tree = ast.parse(launch_file.read_text())
    nodes, hosted = [], []
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and getattr(call.func, "id", "") == "Node":
            kw = {k.arg: k.value.value for k in call.keywords if isinstance(k.value, ast.Constant)}
            nodes.append((kw["package"], kw["executable"]))
            if kw["executable"] == "hexo_graph":       # the composed motion nodes: names hexo_graph hosts
                args = next(k.value for k in call.keywords if k.arg == "arguments")
                hosted += [e.value for e in args.elts]
                assert "name" not in kw, "a name= would rename every node hexo_graph hosts"
    from hexo_motion.nodes.graph_host import MOTION_NODES, NODES
    assert set(MOTION_NODES) <= set(hosted) and set(hosted) <= set(NODES), hosted
    assert {exe for _, exe in nodes} >= {"sim", "can_bridge", "hexo_graph", "recorder"}
    for pkg, exe in nodes:
        path = pathlib.Path(get_package_prefix(pkg)) / "lib" / pkg / exe
        assert path.is_file() and os.access(path, os.X_OK), f"launch file starts {pkg}/{exe}: {path} missing"
