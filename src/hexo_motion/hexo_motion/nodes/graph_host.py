"""`ros2 run hexo_motion hexo_graph`: several of the graph's nodes in ONE process (a component container).

rclpy has no component container on these registries; this is ours. It hosts any set of the
graph's nodes, by name, on one context and one executor, and saves what a process costs each
node (an interpreter, a DDS participant, an executor thread, its share of the scheduler):

    hexo_graph gait_phase promp_generator --ros-args -p use_sim_time:=true -p model_file:=model.json
    hexo_graph pibb_adapter --executor single --ros-args --params-file config/hexo_motion.yaml

NODES lists the names (each node's class, as `ros2 run <package> <name>` runs it alone).
Parameters: `-p name:=value` reaches every hosted node that declares `name`; per node, use a
params file with one section per node name (standard ROS 2 YAML). `--executor` (events, single,
multi; default $HEXO_EXECUTOR or events, hexo_common.executors) and `--threads` for multi. The
adapter's PI^BB updates run on its own worker thread (pibb_adapter_node), so a composed
generator's 500 Hz timer never waits for one. Startup errors of any node: exit code 2 with the
message, the nodes already built are closed. Which grouping is best on 2 cores, and why:
docs/decisions.md, "Executors and composition".
"""
from __future__ import annotations

import argparse
import importlib
import sys

from hexo_common.executors import EXECUTOR_KINDS
from hexo_common.node_main import run_nodes

# name -> (module, class): the nodes a graph process can host
NODES = {
    "can_bridge": ("hexo_can_bridge.bridge_node", "CanBridgeNode"),
    "gait_phase": ("hexo_motion.nodes.gait_phase_node", "GaitPhaseNode"),
    "promp_generator": ("hexo_motion.nodes.promp_generator_node", "PrompGeneratorNode"),
    "pibb_adapter": ("hexo_motion.nodes.pibb_adapter_node", "PibbAdapterNode"),
    "operator_view": ("hexo_motion.nodes.operator_view_node", "OperatorViewNode"),
    "foxglove_bridge": ("hexo_motion.nodes.foxglove_bridge_node", "FoxgloveBridgeNode"),
    "base_heartbeat": ("hexo_motion.nodes.base_heartbeat_node", "BaseHeartbeatNode"),
}


def node_class(name: str):
    """The class of hosted node `name`; ValueError naming the known ones otherwise."""
    if name not in NODES:
        raise ValueError(f"unknown node {name!r}: hexo_graph hosts {', '.join(NODES)}")
    module, cls = NODES[name]
    return getattr(importlib.import_module(module), cls)


MOTION_NODES = ("gait_phase", "promp_generator", "pibb_adapter")


def parse_groups(text: str, required=MOTION_NODES) -> tuple:
    """A process grouping written "gait_phase+promp_generator,pibb_adapter" (a comma between
    processes, + between nodes of one) -> (("gait_phase", "promp_generator"), ("pibb_adapter",)).
    ValueError for an unknown or repeated node, or when the nodes are not exactly `required`."""
    groups = tuple(tuple(n.strip() for n in g.split("+") if n.strip()) for g in text.split(",") if g.strip())
    names = [n for g in groups for n in g]
    unknown = [n for n in names if n not in NODES]
    if unknown:
        raise ValueError(f"unknown node(s) {', '.join(unknown)} in {text!r}: choose from {', '.join(NODES)}")
    if len(names) != len(set(names)) or set(names) != set(required):
        raise ValueError(f"a grouping must name {', '.join(required)} once each, got {text!r}")
    return groups


def parse(argv):
    """(argparse namespace, the --ros-args part) of a hexo_graph command line; SystemExit(2) on
    an unknown or repeated node name."""
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        own, ros = argv[:i], argv[i:]
    else:
        own, ros = argv, []
    ap = argparse.ArgumentParser(prog="hexo_graph", description=__doc__.splitlines()[0])
    ap.add_argument("nodes", nargs="+", metavar="NODE", help=f"nodes to host: {', '.join(NODES)}")
    ap.add_argument("--executor", choices=EXECUTOR_KINDS, default=None,
                    help="executor of the process (default: $HEXO_EXECUTOR, else events)")
    ap.add_argument("--threads", type=int, default=2, help="worker threads of the multi executor (default 2)")
    args = ap.parse_args(own)
    unknown = [n for n in args.nodes if n not in NODES]
    if unknown:
        ap.error(f"unknown node(s) {', '.join(unknown)}: choose from {', '.join(NODES)}")
    if len(set(args.nodes)) != len(args.nodes):
        ap.error("a node is named twice (each hosted node needs its own name)")
    if args.threads < 1:
        ap.error("--threads must be >= 1")
    return args, ros


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args, ros = parse(argv)
    if len(args.nodes) > 1:
        # Several nodes' Python threads in one process (executor, the adapter's worker, the bridge's
        # bus threads): hand the GIL over every 1 ms instead of every 5 ms.
        sys.setswitchinterval(0.001)
    classes = [node_class(n) for n in args.nodes]
    return run_nodes(classes, [sys.argv[0], *ros], name="hexo_graph", executor_kind=args.executor,
                     threads=args.threads)


if __name__ == "__main__":
    sys.exit(main())
