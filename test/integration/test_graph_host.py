"""hexo_graph (nodes.graph_host): several graph nodes in one process, one executor, over DDS."""
from __future__ import annotations

import signal
import time

import pytest

from hexo_motion.demo.processes import NodeProcess, executable
from support.listener import RELIABLE, Listener

pytestmark = pytest.mark.ros


def _phase(leg, z, stamp_s):
    from hexo_msgs.msg import GaitPhase
    from hexo_common.timeconv import to_stamp
    m = GaitPhase(leg=leg, phase=float(z), phase_rate=1.0, cycle_duration=1.0, valid=True)
    m.header.stamp = to_stamp(stamp_s)
    return m


@pytest.mark.parametrize("executor", ["events", "single", "multi"])
def test_composed_nodes_run_in_one_process_and_stop_cleanly(domain_env, training_model, tmp_path, executor):
    """gait_phase + promp_generator + pibb_adapter in ONE hexo_graph process: all three are on
    the graph, the generator answers phase with signed references, and SIGINT stops the process
    with exit code 0 after every node's close()."""
    from hexo_msgs.msg import GaitPhase, JointReference

    proc = NodeProcess(
        [executable("hexo_motion", "hexo_graph"), "gait_phase", "promp_generator", "pibb_adapter",
         "--executor", executor, "--ros-args", "-p", f"model_file:={training_model}"],
        tmp_path / "graph.log", domain_env, label="graph")
    listener = Listener({"/hexo/reference": (JointReference, RELIABLE)}, env=domain_env)
    try:
        phase_pub = listener.publisher(GaitPhase, "/hexo/gait_phase", 50)
        now = lambda: listener.node.get_clock().now().nanoseconds * 1e-9    # noqa: E731
        deadline, t0 = time.monotonic() + 30.0, now()
        names = set()
        while time.monotonic() < deadline and not (listener.count("/hexo/reference") > 50 and
                                                    {"gait_phase", "promp_generator", "pibb_adapter"} <= names):
            assert proc.alive(), proc.log_tail(40)
            t = now()
            phase_pub.publish(_phase("left", (t - t0) % 1.0, t))
            phase_pub.publish(_phase("right", (0.5 + t - t0) % 1.0, t))
            names = {n for n, _ns in listener.node.get_node_names_and_namespaces()}
            time.sleep(0.005)
        assert {"gait_phase", "promp_generator", "pibb_adapter"} <= names, names
        refs = [m for _, m in listener.get("/hexo/reference")]
        assert len(refs) > 50 and all(len(m.signature.mac) > 0 for m in refs[-10:])
        proc.proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 0, proc.log_tail(40)
    finally:
        listener.close()
        proc.stop()


def test_a_node_that_cannot_start_stops_the_process_with_its_error(domain_env, tmp_path):
    proc = NodeProcess([executable("hexo_motion", "hexo_graph"), "gait_phase", "promp_generator"],
                       tmp_path / "graph.log", domain_env, label="graph")
    try:
        assert proc.wait(60) == 2
    finally:
        proc.stop()
    assert "[hexo_graph] error: parameter model_file is required" in proc.log_path.read_text()


def test_unknown_or_repeated_node_names_are_refused(domain_env, tmp_path):
    for args, text in ((["walker"], "unknown node(s) walker"), (["gait_phase", "gait_phase"], "named twice")):
        proc = NodeProcess([executable("hexo_motion", "hexo_graph"), *args], tmp_path / "graph.log", domain_env)
        try:
            assert proc.wait(60) == 2
        finally:
            proc.stop()
        assert text in proc.log_path.read_text()


def test_groupings_are_parsed_and_checked():
    from hexo_motion.nodes.graph_host import parse_groups
    assert parse_groups("gait_phase+promp_generator,pibb_adapter") == (("gait_phase", "promp_generator"),
                                                                         ("pibb_adapter",))
    assert parse_groups(" gait_phase , promp_generator , pibb_adapter ") == (("gait_phase",), ("promp_generator",),
                                                                              ("pibb_adapter",))
    with pytest.raises(ValueError, match="unknown node"):
        parse_groups("gait_phase+walker,promp_generator,pibb_adapter")
    with pytest.raises(ValueError, match="once each"):
        parse_groups("gait_phase+promp_generator")
    with pytest.raises(ValueError, match="once each"):
        parse_groups("gait_phase+promp_generator,pibb_adapter,gait_phase")


def test_a_params_file_gives_each_composed_node_its_own_values(tmp_path):
    import yaml
    from hexo_motion.demo.processes import write_params_file
    path = write_params_file(tmp_path / "p" / "params.yaml", {"gait_phase": {"use_sim_time": True},
                                                             "pibb_adapter": {"seed": 3, "state_file": "s.json"}})
    assert yaml.safe_load(path.read_text()) == {"gait_phase": {"ros__parameters": {"use_sim_time": True}},
                                                "pibb_adapter": {"ros__parameters": {"seed": 3, "state_file": "s.json"}}}


def test_the_demo_bus_choice():
    from hexo_motion.demo.processes import native_vcan
    from hexo_motion.demo.sim_rig import CAN_BUSES, choose_bus
    assert choose_bus("auto") == ("socketcan" if native_vcan() else "unix")
    assert [choose_bus(b) for b in CAN_BUSES] == list(CAN_BUSES)
    with pytest.raises(ValueError, match="unknown CAN bus 'can9'"):
        choose_bus("can9")


@pytest.mark.skipif(__import__("os").geteuid() != 0, reason="needs root (CAP_SYS_NICE) to set SCHED_FIFO")
def test_realtime_priority_puts_the_node_process_on_sched_fifo(domain_env, tmp_path):
    import os
    proc = NodeProcess.graph(["gait_phase"], tmp_path, domain_env, params={"realtime_priority": 30})
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and "real time:" not in proc.log_path.read_text():
            assert proc.alive(), proc.log_tail(20)
            time.sleep(0.1)
        assert "real time: SCHED_FIFO priority 30 on" in proc.log_path.read_text()
        tids = os.listdir(f"/proc/{proc.proc.pid}/task")
        assert {os.sched_getscheduler(int(t)) for t in tids} == {os.SCHED_FIFO}
    finally:
        proc.stop()
