"""config/hexo_motion.yaml: only parameters the nodes declare (a renamed one would be silently
ignored by rclpy), with values of the declared types and ranges, and no copy of a default."""
import pathlib

import yaml

REPO = pathlib.Path(__file__).resolve().parents[2]
# Nodes whose parameters come from a hexo_common.parameters table (module, attribute): their YAML
# entries are checked against the declared types and ranges, not only the names.
TABLES = {"gait_phase": ("hexo_motion.nodes.gait_phase_node", "PARAMS"),
          "promp_generator": ("hexo_motion.nodes.promp_generator_node", "PARAMS"),
          "pibb_adapter": ("hexo_motion.nodes.pibb_adapter_node", "PARAMS")}


def test_the_yaml_holds_no_copy_of_a_default():
    """Each default exists once, in the code: a node section of the params file may only set
    a value that differs from the node's declared default (else it is a copy that drifts)."""
    import importlib

    import pytest
    pytest.importorskip("rclpy")
    from hexo_common.parameters import flatten

    doc = yaml.safe_load((REPO / "config" / "hexo_motion.yaml").read_text())
    copies = []
    for node, (module, attr) in TABLES.items():
        table = getattr(importlib.import_module(module), attr)
        values = flatten((doc.get(node) or {}).get("ros__parameters") or {})
        copies += [f"{node}: {n}" for n, v in values.items() if n in table.by_name and table.by_name[n].default == v]
    assert not copies, f"config/hexo_motion.yaml repeats the defaults of {copies}"
    assert set(doc) <= {"/**", *TABLES}, f"sections of nodes without a parameter table: {sorted(set(doc) - {'/**', *TABLES})}"


def test_the_parameters_page_is_current():
    """docs/parameters.md is generated from the tables (tools/parameters_doc.py --check)."""
    import subprocess
    import sys

    import pytest
    pytest.importorskip("rclpy")
    r = subprocess.run([sys.executable, str(REPO / "tools" / "parameters_doc.py"), "--check"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def test_yaml_values_fit_the_declared_types_and_ranges():
    import importlib

    import pytest
    pytest.importorskip("rclpy")
    from hexo_common.parameters import flatten

    doc = yaml.safe_load((REPO / "config" / "hexo_motion.yaml").read_text())
    problems = []
    for node, (module, attr) in TABLES.items():
        table = getattr(importlib.import_module(module), attr)
        problems += table.check_values(flatten((doc.get(node) or {}).get("ros__parameters") or {}),
                                       where=f"{node}: ")
    assert not problems, "config/hexo_motion.yaml: " + "; ".join(problems)


def test_the_yaml_check_catches_a_wrong_type_and_a_value_out_of_range():
    import pytest
    pytest.importorskip("rclpy")
    from hexo_motion.nodes.gait_phase_node import PARAMS

    assert PARAMS.check_values({"on_fraction": "0.2", "gyro_axis": 3, "refractory": 0.3}) == [
        "on_fraction: expected a number, got str '0.2'", "gyro_axis: 3 is above the allowed range [0, 2]"]


def test_per_run_parameters_are_left_to_the_command_line():
    """A node's entry in a params file beats a plain `-p name:=value` (rcl: node-specific over
    wildcard), so `--params-file hexo_motion.yaml -p model_file:=m.json` would silently keep
    the file's value: the per-run parameters must not be in the file."""
    doc = yaml.safe_load((REPO / "config" / "hexo_motion.yaml").read_text())
    for node, section in doc.items():
        params = (section or {}).get("ros__parameters") or {}
        assert not {"model_file", "state_file"} & set(params), f"{node} sets a per-run parameter"


def test_a_node_takes_the_params_file_and_a_model_from_the_command_line(tmp_path):
    import os
    import time

    import pytest
    pytest.importorskip("rclpy")
    from support.live_model import training_model_file
    from hexo_motion.demo.processes import NodeProcess, ros_env

    from hexo_common.signing import create_key_file
    model = training_model_file(tmp_path)
    create_key_file(str(tmp_path / "command.key"))       # the adapter signs its weights
    env = ros_env(domain_id=os.getpid() % 50 + 150, extra={"HEXO_KEY_FILE": str(tmp_path / "command.key")})
    proc = NodeProcess.node("hexo_motion", "pibb_adapter", tmp_path, env,
                            params={"model_file": str(model), "pibb_adapter:cost_mode": "interaction_torque"},
                            args=["--ros-args", "--params-file", str(REPO / "config" / "hexo_motion.yaml")])
    try:
        deadline = time.monotonic() + 20.0
        while proc.alive() and time.monotonic() < deadline and "PI^BB adapter:" not in proc.log_path.read_text():
            time.sleep(0.2)
        text = proc.log_path.read_text()
        assert proc.alive(), text
    finally:
        proc.stop()
    assert "PI^BB adapter: cost_mode interaction_torque" in text, text
