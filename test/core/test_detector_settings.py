"""One construction of a leg's event detection for the live node and offline segmentation."""
from hexo_motion.core.gait_event_detection import DetectorSettings, GyroEventDetector, leg_event_tracker


def test_settings_reach_every_part_of_the_tracker():
    s = DetectorSettings(body_weight=700.0, on_fraction=0.3, off_fraction=0.1, refractory_s=0.25,
                         min_cycle_s=0.5, max_cycle_s=2.5, gyro=True, gyro_sign=-1.0)
    tr = leg_event_tracker("left", s)
    assert tr.force.weight == 700.0 and tr.force.on_fraction == 0.3 and tr.force.off_fraction == 0.1
    assert isinstance(tr.gyro, GyroEventDetector) and tr.gyro.sign == -1.0
    # Force and gyro share the tracker's validator, which carries the plausibility settings.
    assert tr.force.validator is tr.validator and tr.gyro.validator is tr.validator
    assert (tr.validator.refractory_s, tr.validator.min_cycle_s, tr.validator.max_cycle_s) == (0.25, 0.5, 2.5)


def test_defaults_auto_calibrate_and_have_no_gyro():
    tr = leg_event_tracker("right")
    assert tr.force.body_weight is None and tr.gyro is None
