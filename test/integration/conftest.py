"""Shared fixtures of the closed-loop tests: a model learned from simulated training wearers, a
listener node that records topics in the background, and the graph's processes."""
from __future__ import annotations

import os
import pathlib
import random
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from hexo_motion.core import promp_io                      # noqa: E402
from hexo_motion.core.promp import ProMP                   # noqa: E402
from hexo_motion.demo.processes import NodeProcess, ros_env  # noqa: E402

JOINTS = ["left_hip", "left_knee", "right_hip", "right_knee"]


@pytest.fixture(scope="session")
def domain_env():
    return ros_env(domain_id=random.Random(os.getpid() * 7).randrange(120, 230))


@pytest.fixture(scope="session")
def training_model(tmp_path_factory) -> pathlib.Path:
    """A ProMP learned from the simulator's three training wearers (true joint angles, paired
    left/right cycles), as the offline learning would produce from their bags."""
    from hexo_sim_node.subjects import get_subject
    from hexo_sim_node.wearer import VirtualWearer
    demos = []
    for seed, name in enumerate(("train_1", "train_2", "train_3")):
        wearer = VirtualWearer(get_subject(name), seed=seed)
        t = np.arange(0.0, 20.0, 0.002)
        states = [wearer.state(x) for x in t]
        pos = np.array([s.position for s in states])
        hs_l = np.flatnonzero(np.diff(np.array([s.stride_index[0] for s in states])) > 0) + 1
        hs_r = np.flatnonzero(np.diff(np.array([s.stride_index[1] for s in states])) > 0) + 1
        for a, b in zip(hs_l[:-1], hs_l[1:]):
            right = [(c, d) for c, d in zip(hs_r[:-1], hs_r[1:]) if a <= c < b]
            if not right:
                continue
            c, d = right[0]
            E = 100
            zl = np.arange(E) / E
            left = np.column_stack([np.interp(zl * (b - a) + a, np.arange(len(t)), pos[:, j]) for j in (0, 1)])
            rightq = np.column_stack([np.interp(zl * (d - c) + c, np.arange(len(t)), pos[:, j]) for j in (2, 3)])
            demos.append(np.column_stack([left, rightq]))
    model = ProMP.fit(demos, JOINTS)
    path = tmp_path_factory.mktemp("model") / "model.json"
    promp_io.save(model, path)
    return path


class Listener:
    """An rclpy node spinning in a thread, keeping (receive time, message) per topic."""

    def __init__(self, env: dict, topics: dict):
        os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("test_listener", context=self.context)
        self.data = {name: [] for name in topics}
        self.lock = threading.Lock()
        from rclpy.qos import qos_profile_sensor_data
        for name, (cls, reliable) in topics.items():
            qos = 100 if reliable else qos_profile_sensor_data
            self.node.create_subscription(cls, name, lambda m, n=name: self._keep(n, m), qos)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.running = True
        self.thread.start()

    def _keep(self, name, msg):
        with self.lock:
            self.data[name].append((time.monotonic(), msg))

    def _spin(self):
        while self.running and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def publisher(self, cls, topic, depth=10):
        return self.node.create_publisher(cls, topic, depth)

    def get(self, name):
        with self.lock:
            return list(self.data[name])

    def close(self):
        self.running = False
        self.thread.join(2.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def start(env, log_dir, package, exe, params=None, args=()):
    """A graph node on the simulator's clock (sim_host always publishes /clock)."""
    return NodeProcess.node(package, exe, log_dir, env, params={"use_sim_time": True, **(params or {})}, args=args)


def sim_host(env, log_dir, subject, seconds, seed=0, channel="hexo_test", rate=0.5):
    """The simulated exoskeleton + bridge process, at `rate` x real time: half speed leaves the
    2-core CI machine headroom, so a busy moment delays messages instead of making inputs stale."""
    return NodeProcess.module("hexo_motion.demo.sim_host", log_dir, env, label=f"sim_host_{subject}",
                              args=["--subject", subject, "--seed", str(seed), "--duration", str(seconds),
                                    "--channel", channel, "--rate", str(rate)])
