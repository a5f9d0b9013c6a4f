"""TRANSITIONAL: the names test/offline/test_evaluate.py still imports from here.

The module was split (gait_event, cycle_validation, gait_event_detection, cycle_segmentation,
event_scoring); delete this file once that test imports from the new modules.
"""
from .cycle_segmentation import heel_strikes  # noqa: F401
from .gait_event_detection import detect_force_events  # noqa: F401
