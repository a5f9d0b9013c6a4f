"""config/hexo_motion.yaml only sets parameters the nodes declare (a renamed parameter would be
silently ignored by rclpy otherwise)."""
import pathlib
import re

import yaml

REPO = pathlib.Path(__file__).resolve().parents[2]
NODES = {"gait_phase": "gait_phase_node.py", "promp_generator": "promp_generator_node.py",
         "pibb_adapter": "pibb_adapter_node.py"}

# Nodes whose parameters come from a hexo_common.parameters table (module, attribute): their YAML
# entries are checked against the declared types and ranges, not only the names.
TABLES = {"gait_phase": ("hexo_motion.nodes.gait_phase_node", "PARAMS"),
          "promp_generator": ("hexo_motion.nodes.promp_generator_node", "PARAMS")}


def test_every_yaml_parameter_is_declared_by_its_node():
    doc = yaml.safe_load((REPO / "config" / "hexo_motion.yaml").read_text())
    for node, source in NODES.items():
        params = doc[node]["ros__parameters"]
        assert params, f"no parameters for {node}"
        if node in TABLES:      # declared from a parameter table: names, types and ranges checked below
            continue
        text = (REPO / "src" / "hexo_motion" / "hexo_motion" / "nodes" / source).read_text()
        declared = set(re.findall(r'\("([a-z_.]+)",', text))
        unknown = sorted(set(params) - declared)
        assert not unknown, f"{node}: config/hexo_motion.yaml sets undeclared parameters {unknown}"


def test_yaml_values_fit_the_declared_types_and_ranges():
    import importlib

    import pytest
    pytest.importorskip("rclpy")
    from hexo_common.parameters import flatten

    doc = yaml.safe_load((REPO / "config" / "hexo_motion.yaml").read_text())
    problems = []
    for node, (module, attr) in TABLES.items():
        table = getattr(importlib.import_module(module), attr)
        problems += table.check_values(flatten(doc[node]["ros__parameters"]), where=f"{node}: ")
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
    for node in NODES:
        params = doc[node]["ros__parameters"]
        assert not {"model_file", "state_file"} & set(params), f"{node} sets a per-run parameter"


def test_a_node_takes_the_params_file_and_a_model_from_the_command_line(tmp_path):
    import os
    import time

    import pytest
    pytest.importorskip("rclpy")
    from hexo_live_model import training_model_file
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
