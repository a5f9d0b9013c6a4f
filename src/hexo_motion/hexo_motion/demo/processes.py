"""Start and stop the graph's nodes as real processes, the way `ros2 run` would.

Each node runs from its ament location (<prefix>/lib/<pkg>/<exe>, found through the ament index),
with its log in a file, in an environment where DDS stays on this machine (shared-memory
transport only, a ROS_DOMAIN_ID of this run). Stopping sends SIGINT (what Ctrl-C does: nodes
finalise bags and state), then SIGTERM, then SIGKILL, each after a grace period.
"""
from __future__ import annotations

import math
import os
import pathlib
import signal
import socket
import subprocess
import sys
import time

from ament_index_python.packages import get_package_prefix


def ros_env(domain_id: int | None = None, extra: dict | None = None) -> dict:
    env = dict(os.environ)
    env["FASTDDS_BUILTIN_TRANSPORTS"] = "SHM"
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(domain_id if domain_id is not None else env.get("ROS_DOMAIN_ID", (os.getpid() % 200) + 10))
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra or {})
    return env


def executable(package: str, name: str) -> str:
    path = pathlib.Path(get_package_prefix(package)) / "lib" / package / name
    if not path.is_file():
        raise FileNotFoundError(f"{package}/{name} is not installed at {path} (run `make build`)")
    return str(path)


def ros_args(params: dict | None = None, remaps: dict | None = None, name: str | None = None) -> list[str]:
    """--ros-args -p k:=v ... for a node command line (lists and bools in YAML form); [] if empty."""
    if not (params or remaps or name):
        return []
    out = ["--ros-args"]
    if name:
        out += ["-r", f"__node:={name}"]
    for key, value in (params or {}).items():
        if isinstance(value, bool):
            value = "true" if value else "false"
        elif isinstance(value, (list, tuple)):
            value = "[" + ",".join(str(v) for v in value) + "]"
        out += ["-p", f"{key}:={value}"]
    for src, dst in (remaps or {}).items():
        out += ["-r", f"{src}:={dst}"]
    return out


class NodeProcess:
    """One running node; `stop()` shuts it down like Ctrl-C and returns its exit code."""

    def __init__(self, cmd: list[str], log_path, env: dict, label: str | None = None):
        self.label = label or pathlib.Path(cmd[0]).name
        self.log_path = pathlib.Path(log_path)
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT, env=env,
                                     start_new_session=True)

    @classmethod
    def node(cls, package: str, exe: str, log_dir, env: dict, params=None, args=(), remaps=None, name=None):
        cmd = [executable(package, exe), *args, *ros_args(params, remaps, name)]
        return cls(cmd, pathlib.Path(log_dir) / f"{name or exe}.log", env, label=name or exe)

    @classmethod
    def graph(cls, nodes, log_dir, env: dict, params=None, params_file=None):
        """The motion nodes `nodes` (names of nodes.graph_host.NODES) in one process: the node's
        own executable for one, `hexo_graph` for several; `params` (-p, every node) and
        `params_file` (per node name) as for `ros2 run`. Labelled "a+b"."""
        nodes = list(nodes)
        label = "+".join(nodes)
        extra = ["--params-file", str(params_file)] if params_file else []
        if len(nodes) == 1:
            package = "hexo_can_bridge" if nodes[0] == "can_bridge" else "hexo_motion"
            cmd = [executable(package, nodes[0]), *ros_args(params)]
        else:
            cmd = [executable("hexo_motion", "hexo_graph"), *nodes, *ros_args(params)]
        if extra:
            cmd += extra if "--ros-args" in cmd else ["--ros-args", *extra]
        return cls(cmd, pathlib.Path(log_dir) / f"{label}.log", env, label=label)

    @classmethod
    def module(cls, module: str, log_dir, env: dict, args=(), label=None):
        cmd = [sys.executable, "-m", module, *args]
        label = label or module.rsplit(".", 1)[-1]
        return cls(cmd, pathlib.Path(log_dir) / f"{label}.log", env, label=label)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait(self, timeout: float | None = None) -> int | None:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, grace: float = 10.0) -> int:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.proc.poll() is not None:
                break
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                break
            if self.wait(grace) is not None:
                break
        self._log.close()
        return self.proc.wait()

    def cpu_seconds(self) -> float:
        """CPU time (user + system, s) the process has used so far; NaN once it is gone."""
        return process_cpu_seconds(self.proc.pid)

    def log_tail(self, lines: int = 20) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


def write_params_file(path, per_node: dict) -> pathlib.Path:
    """A ROS 2 parameters file ({node name: {parameter: value}} as `<node>: ros__parameters:`
    sections) at `path` (folders made); returns the path."""
    import yaml

    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump({node: {"ros__parameters": dict(values)} for node, values in per_node.items()},
                                   sort_keys=True))
    return path


def process_cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of process `pid` (all its threads) from /proc; NaN when it is gone
    or /proc is not there."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def free_domain_id(rng, low: int = 100, high: int = 200, tries: int = 6, probe: float = 1.5) -> int:
    """A ROS_DOMAIN_ID in [low, high) on which no other participant was seen for `probe` s (on
    this machine, shared-memory transport): another graph on the same domain would mix its topics
    with ours (its references, signed with another key, are rejected by our bridge, but a report
    would see them). After `tries` busy domains the last candidate is returned."""
    import rclpy

    os.environ.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "SHM")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    domain = rng.randrange(low, high)
    for _ in range(tries):
        ctx = rclpy.context.Context()
        rclpy.init(context=ctx, domain_id=domain)
        busy = False
        try:
            node = rclpy.create_node("hexo_domain_probe", context=ctx, start_parameter_services=False)
            end = time.monotonic() + probe
            while time.monotonic() < end and not busy:
                busy = any(n != "hexo_domain_probe" for n in node.get_node_names())
                time.sleep(0.1)
            node.destroy_node()
        finally:
            rclpy.try_shutdown(context=ctx)
        if not busy:
            return domain
        domain = rng.randrange(low, high)
    return domain


def native_vcan(channel: str = "vcan0") -> bool:
    """True when this kernel has SocketCAN and `channel` exists (a laptop after `modprobe vcan`)."""
    if not hasattr(socket, "AF_CAN"):
        return False
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError:
        return False
    try:
        s.bind((channel,))
        return True
    except OSError:
        return False
    finally:
        s.close()


def wait_for(predicate, timeout: float, poll: float = 0.05, what: str = "condition") -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(poll)
    raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")
