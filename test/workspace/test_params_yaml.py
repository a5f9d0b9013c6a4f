"""config/hexo_motion.yaml only sets parameters the nodes declare (a renamed parameter would be
silently ignored by rclpy otherwise)."""
import pathlib
import re

import yaml

REPO = pathlib.Path(__file__).resolve().parents[2]
NODES = {"gait_phase": "gait_phase_node.py", "promp_generator": "promp_generator_node.py",
         "pibb_adapter": "pibb_adapter_node.py"}


def test_every_yaml_parameter_is_declared_by_its_node():
    doc = yaml.safe_load((REPO / "config" / "hexo_motion.yaml").read_text())
    for node, source in NODES.items():
        text = (REPO / "src" / "hexo_motion" / "hexo_motion" / "nodes" / source).read_text()
        declared = set(re.findall(r'\("([a-z_.]+)",', text))
        params = doc[node]["ros__parameters"]
        assert params, f"no parameters for {node}"
        unknown = sorted(set(params) - declared)
        assert not unknown, f"{node}: config/hexo_motion.yaml sets undeclared parameters {unknown}"
