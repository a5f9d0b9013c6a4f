#!/usr/bin/env python3
"""Write (or check) docs/parameters.md: every node's parameters from its table in the code.

The tables (hexo_common.parameters) hold each default once; this page is generated from them,
so it cannot drift. `python tools/parameters_doc.py` rewrites the page, `--check` exits 1 when
the page differs from the code (test/workspace/test_params_doc.py runs it).
"""
from __future__ import annotations

import argparse
import importlib
import pathlib
import sys

REPO = pathlib.Path(__file__).resolve().parents[1]
PAGE = REPO / "docs" / "parameters.md"
# (ros2 run package executable, module holding PARAMS)
NODES = [("hexo_can_bridge", "can_bridge", "hexo_can_bridge.bridge_node"),
         ("hexo_motion", "gait_phase", "hexo_motion.nodes.gait_phase_node"),
         ("hexo_motion", "promp_generator", "hexo_motion.nodes.promp_generator_node"),
         ("hexo_motion", "pibb_adapter", "hexo_motion.nodes.pibb_adapter_node"),
         ("hexo_motion", "base_heartbeat", "hexo_motion.nodes.base_heartbeat_node"),
         ("hexo_motion", "operator_view", "hexo_motion.nodes.operator_view_node"),
         ("hexo_motion", "foxglove_bridge", "hexo_motion.nodes.foxglove_bridge_node"),
         ("hexo_sim_node", "sim", "hexo_sim_node.sim_node")]


def render() -> str:
    from hexo_common.parameters import markdown_table

    out = ["# Node parameters", "",
           "Generated from the parameter tables in the code by `python tools/parameters_doc.py` (do not edit by",
           "hand; `test/workspace/test_params_doc.py` fails when this page and the code differ). Every default",
           "exists once, in the node's table or the core config dataclass it reads. Parameters are read-only",
           "unless marked settable at run time; a `set_parameters` call is checked against type and range and",
           "refused with the reason. `config/hexo_motion.yaml` sets only the shared joint limits; override a",
           "value with `-p <name>:=<value>` or a params file of your own.", ""]
    for package, exe, module in NODES:
        params = importlib.import_module(module).PARAMS
        out += [f"## `ros2 run {package} {exe}`", "", markdown_table(params), ""]
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 when docs/parameters.md is not current")
    a = ap.parse_args(argv)
    text = render()
    if a.check:
        current = PAGE.read_text() if PAGE.exists() else ""
        if current != text:
            print(f"{PAGE} is not current: run python tools/parameters_doc.py", file=sys.stderr)
            return 1
        return 0
    PAGE.write_text(text)
    print(f"wrote {PAGE}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
