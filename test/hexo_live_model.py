"""The old name of support.live_model, kept ONLY for test/vcan/test_closed_loop_vcan.py (the VM
group, left unchanged when the helpers moved to test/support/). Host tests import
support.live_model; delete this file once test/vcan imports that too."""
from support.live_model import training_model_file  # noqa: F401

__all__ = ["training_model_file"]
