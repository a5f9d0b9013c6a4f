"""Fixtures of the operator view tests: a DDS domain with a signing key of its own, and the
learned ProMP of the closed-loop tests (test/support/live_model.py)."""
from __future__ import annotations

import os
import random

import pytest


@pytest.fixture(scope="session")
def view_env(tmp_path_factory):
    """The graph's environment (its own domain and command key, like test/integration's domain_env)."""
    pytest.importorskip("rclpy")
    from hexo_common.signing import create_key_file
    from hexo_motion.demo.processes import ros_env
    key = tmp_path_factory.mktemp("view_key") / "command.key"
    create_key_file(str(key))
    return ros_env(domain_id=free_domain(random.Random(os.getpid() * 13)), extra={"HEXO_KEY_FILE": str(key)})


def free_domain(rng, tries: int = 8) -> int:
    """A ROS_DOMAIN_ID in which no other node is discovered within 1.5 s (parallel test sessions
    on this machine pick random domains too: a shared domain would mix two graphs)."""
    import time

    import rclpy
    domain = rng.randrange(120, 230)
    for _ in range(tries):
        ctx = rclpy.context.Context()
        rclpy.init(context=ctx, domain_id=domain)
        node = rclpy.create_node("view_domain_probe", context=ctx, start_parameter_services=False)
        try:
            time.sleep(1.5)
            others = [n for n in node.get_node_names() if n != "view_domain_probe"]
        finally:
            node.destroy_node()
            rclpy.shutdown(context=ctx)
        if not others:
            return domain
        domain = rng.randrange(120, 230)
    return domain


@pytest.fixture(scope="session")
def view_model(tmp_path_factory):
    from support.live_model import training_model_file
    return training_model_file(tmp_path_factory.mktemp("view_model"))
