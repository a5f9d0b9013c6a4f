"""Table-3 numbers: per-cycle R, before/after, convergence cycle, on hand-made series."""
import numpy as np
import pytest

from hexo_motion.core.tracking_metrics import per_cycle_rmse, series_summary


def test_per_cycle_rmse_matches_a_hand_computation():
    t = np.arange(0, 3, 0.01)
    meas = np.column_stack([np.sin(t), np.cos(t)])
    ref = meas + np.where(t < 1, 0.3, 0.1)[:, None] * np.array([1.0, -2.0])
    r = per_cycle_rmse(t, ref, t, meas, [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(r[0], [0.3, 0.6], atol=1e-12)
    np.testing.assert_allclose(r[1], [0.1, 0.2], atol=1e-12)
    # The last cycle ends at 3.0: samples up to 2.99 count.
    np.testing.assert_allclose(r[2], [0.1, 0.2], atol=1e-12)


def test_reference_is_interpolated_to_measurement_times():
    ref_t = np.array([0.0, 1.0, 2.0])
    ref_q = np.array([[0.0], [1.0], [2.0]])
    meas_t = np.array([0.25, 0.5, 0.75, 1.25])
    meas_q = np.array([[0.25], [0.5], [0.75], [1.5]])
    r = per_cycle_rmse(ref_t, ref_q, meas_t, meas_q, [0.0, 1.0, 2.0])
    assert r[0, 0] == pytest.approx(0.0)
    assert np.isnan(r[1, 0])               # one sample only: not a cycle


def test_summary_definitions_on_a_hand_made_series():
    r = [0.30, 0.20, 0.12, 0.11, 0.13, 0.10, 0.11, 0.12]
    s = series_summary(r)
    assert s["before"] == 0.30
    assert s["after"] == pytest.approx(0.11)           # median of the last five
    # band: 0.11 + max(0.011, 0.01, 3 sigma of the late R) with sigma = 1.4826 * MAD(0.13, 0.10, 0.11, 0.12)
    # = 1.4826 * 0.01 -> 0.11 + 0.0445; the first cycle inside it (and the medians after) is cycle 3.
    assert s["convergence_cycle"] == 3
    assert series_summary([0.1])["convergence_cycle"] is None
