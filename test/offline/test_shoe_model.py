"""The shoe-force model (offline.shoe_model) and the cadence model of the importer, checked against their documented properties."""
import math

import numpy as np
import pytest

from hexo_motion.core.cycle_segmentation import heel_strikes, toe_offs
from hexo_motion.core.gait_event_detection import detect_force_events
from hexo_motion.offline.importer import stride_time_from_speed
from hexo_motion.offline.shoe_model import shoe_forces

W = 700.0


def _stance(stride=1.0, n=6, offset=0.5, stance=0.6):
    k = np.arange(n)
    left = np.column_stack([k, k + stance]) * stride
    right = np.column_stack([k + offset, k + offset + stance]) * stride
    return {"left": left, "right": right}


def test_load_is_shared_never_exceeds_weight_and_rolls_heel_to_forefoot():
    t = np.arange(0.0, 6.0, 0.002)
    f = shoe_forces(t, _stance(), W)
    total = f.sum(axis=1)
    assert np.all(f >= 0) and total.max() <= W + 1e-9
    # single support of the left foot (t in [0.1 + 0.06, 0.5)): it carries the whole weight
    single = (t % 1.0 > 0.17) & (t % 1.0 < 0.49)
    np.testing.assert_allclose(f[single, 0] + f[single, 1], W, rtol=1e-12)
    # heel only in the first 10 % of stance, forefoot only after 60 % of it (stance 0.6 s)
    early = (t % 1.0 > 0.01) & (t % 1.0 < 0.06)
    late = (t % 1.0 > 0.37) & (t % 1.0 < 0.49)
    assert np.all(f[early, 1] == 0) and np.all(f[late, 0] == 0)
    # swing of the left foot: no load
    swing = (t % 1.0 > 0.6) & (t % 1.0 < 0.99)
    assert np.all(f[swing, :2] == 0)


def test_the_gait_events_core_finds_the_modelled_strikes_and_toe_offs():
    t = np.arange(0.0, 6.0, 0.005)
    f = shoe_forces(t, _stance(), W)
    ev = detect_force_events(t, f[:, 0], f[:, 1], "left")
    hs, to = heel_strikes(ev), toe_offs(ev)
    # onset on a 60 ms ramp, 5 % threshold: the detected strike lags the modelled one by < 5 ms
    np.testing.assert_allclose(hs, np.arange(6), atol=0.005)
    assert np.all(hs >= np.arange(6))
    np.testing.assert_allclose(to, np.arange(6) + 0.6, atol=0.005)


def test_cadence_model_matches_treadmill_norms():
    # 95 and 125 steps/min are typical adult cadences at 0.9 and 1.6 m/s (2 steps per stride)
    assert 120 / stride_time_from_speed(0.9) == pytest.approx(95, abs=6)
    assert 120 / stride_time_from_speed(1.6) == pytest.approx(125, abs=6)
    assert stride_time_from_speed(1.3) == pytest.approx(1.08)
    with pytest.raises(ValueError, match="positive"):
        stride_time_from_speed(math.nan)
