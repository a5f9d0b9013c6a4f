"""Fixtures of the operator view tests: a DDS domain with a signing key of its own, and the
learned ProMP of the closed-loop tests (test/hexo_live_model.py)."""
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
    return ros_env(domain_id=random.Random(os.getpid() * 13).randrange(120, 230), extra={"HEXO_KEY_FILE": str(key)})


@pytest.fixture(scope="session")
def view_model(tmp_path_factory):
    from hexo_live_model import training_model_file
    return training_model_file(tmp_path_factory.mktemp("view_model"))
