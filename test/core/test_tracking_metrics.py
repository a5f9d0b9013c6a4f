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


# ------------------------------------------------------------------------ empty input (issue 10)
def test_per_cycle_rmse_on_empty_input_returns_empty_output():
    # every reference held and filtered out: the demo crashed with "cannot reshape array of size 0"
    r = per_cycle_rmse(np.array([]), np.zeros((0, 2)), np.arange(0, 3, 0.01), np.zeros((300, 2)), [0.0, 1.0, 2.0])
    assert r.shape == (2, 2) and np.isnan(r).all()
    r = per_cycle_rmse([], [], [], [], [0.0, 1.0, 2.0])
    assert r.shape[0] == 2 and np.isnan(r).all()
    assert per_cycle_rmse([], [], [], [], []).shape == (0, 0)
    assert per_cycle_rmse(np.arange(3.0), np.zeros((3, 2)), [], [], []).shape == (0, 2)
    summary = series_summary(np.full(4, np.nan))             # no cycle left: nothing to summarise
    assert summary["cycles"] == 0 and summary["convergence_cycle"] is None and np.isnan(summary["after"])
    with pytest.raises(ValueError, match="positions do not fit"):
        per_cycle_rmse([0.0, 1.0, 2.0], [1.0, 2.0], [0.0], [0.0], [0.0, 1.0])


# ------------------------------------------------------------------------ control accounting
from hypothesis import given, settings, strategies as st  # noqa: E402

from hexo_motion.core.tracking_metrics import (commanded_motion, cycle_exclusions, drive_episodes,  # noqa: E402
                                               stops_text, violations_total)


def test_drive_episodes_count_stops_resets_and_leave_out_start_up_and_the_end():
    t = np.arange(0.0, 3.0, 0.1)
    off = np.ones(t.size, bool)
    reason = ["STARTUP"] * t.size
    off[5:12] = False                      # operator reset at 0.5 s
    reason[12:15] = ["SENSOR_STALE"] * 3   # stop at 1.2 s, reset at 1.5 s
    off[15:25] = False
    reason[25:] = ["BRIDGE_SHUTDOWN"] * (t.size - 25)
    ep = drive_episodes(t, off, reason)
    assert ep["enabled_at"] == pytest.approx(0.5) and ep["resets"] == 2
    assert [(s["t"], s["reason"]) for s in ep["stops"]] == [(pytest.approx(1.2), "SENSOR_STALE")]
    assert [s["reason"] for s in ep["after_walk"]] == ["BRIDGE_SHUTDOWN"]
    labels = [(round(a, 3), round(b, 3), why) for a, b, why in ep["intervals"]]
    assert labels[0] == (-np.inf, 0.5, "before the drives were enabled")
    assert labels[1] == (1.1, 1.5, "safe stop (SENSOR_STALE)")     # from the last ON sample
    # a stop that starts after the walk ended (sensors stale because the simulator finished)
    reason2 = list(reason)
    reason2[25:] = ["SENSOR_STALE"] * (t.size - 25)
    assert len(drive_episodes(t, off, reason2, walk_end=2.45)["stops"]) == 1
    assert len(drive_episodes(t, off, reason2)["stops"]) == 2
    assert stops_text(drive_episodes(t, off, reason2)["stops"]) == "this stage safe-stopped (2 times: SENSOR_STALE x2)"
    # never enabled / nothing recorded: one interval over everything
    assert drive_episodes(t, np.ones(t.size, bool), ["STARTUP"] * t.size)["intervals"] == [
        (-np.inf, np.inf, "drives never enabled")]
    assert drive_episodes([], [], [])["intervals"] == [(-np.inf, np.inf, "no status recorded")]
    # a silent status stream while on: control unknown, not a safe stop
    gap = drive_episodes([0.0, 0.1, 2.5, 2.6], [False] * 4, [""] * 4)
    assert gap["status_gaps"] == 1 and gap["stops"] == [] and (0.1, 2.5, "no status (control unknown)") in gap["intervals"]


def test_cycle_exclusions_name_the_first_reason():
    why = cycle_exclusions([0, 1, 2, 3, 4], [(-np.inf, 0.5, "before"), (2.9, np.inf, "stop")], held_t=[1.5, 1.6])
    assert why == ["before", "reference held (2 samples)", "stop", "stop"]
    assert cycle_exclusions([0, 1], []) == [""] and cycle_exclusions([], []) == []


def _bounded_walk(seed, n, vmax, amax, period):
    """A position sequence that obeys |dq| <= vmax T and |d2q| <= amax T^2 by construction."""
    rng = np.random.default_rng(seed)
    v = np.zeros(n)
    for k in range(1, n):
        v[k] = np.clip(v[k - 1] + rng.uniform(-1, 1) * amax * period, -vmax, vmax)
    return np.cumsum(v * period)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.integers(3, 400), st.floats(0.5, 20.0), st.floats(10.0, 500.0),
       st.sampled_from([0.002, 0.005]), st.floats(0.0, 0.4))
def test_a_stream_inside_the_envelope_has_no_violation_even_with_jittered_stamps_and_lost_messages(
        seed, n, vmax, amax, period, jitter):
    rng = np.random.default_rng(seed + 1)
    q = _bounded_walk(seed, n, vmax, amax, period)
    t = np.arange(n) * period + rng.uniform(-jitter, jitter, n) * period      # stamps jitter, order kept
    t = np.maximum.accumulate(t)
    seq = np.arange(1, n + 1)
    keep = np.ones(n, bool)
    keep[rng.choice(n, size=min(n // 10, n - 2), replace=False)[1:]] = False  # the recorder missed some
    keep[0] = keep[-1] = True
    m = commanded_motion(t[keep], q[keep, None], -1e9, 1e9, vmax, amax, sequence=seq[keep], period=period)
    assert violations_total(m) == 0
    assert m["max_velocity"][0] <= vmax * (1 + 1e-6)
    assert m["missed"] == int((~keep).sum())


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.integers(10, 300), st.floats(2.01, 50.0))
def test_an_injected_step_is_counted_exactly(seed, n, factor):
    vmax, amax, period = 6.0, 200.0, 0.002
    q = _bounded_walk(seed, n, vmax, amax, period)
    k = n // 2
    q[k:] += factor * vmax * period         # one step > 2 x the velocity limit: > vmax T whatever q moved by
    m = commanded_motion(np.arange(n) * period, q, -1e9, 1e9, vmax, amax)
    # independent: the step's sample is the only velocity violation iff it exceeds vmax T
    dq = np.diff(q)
    assert m["velocity_violations"] == [int((np.abs(dq) > vmax * period * (1 + 1e-6)).sum())]
    assert m["velocity_violations"][0] >= 1
    assert m["max_velocity"][0] == pytest.approx(np.abs(dq).max() / period)
    d2 = np.abs(np.diff(q, 2))
    assert m["acceleration_violations"] == [int((d2 > amax * period ** 2 * (1 + 1e-6)).sum())]


def test_positions_out_of_range_and_non_finite_samples_are_violations():
    t = np.arange(5) * 0.002
    q = np.array([[0.0], [0.001], [np.nan], [0.002], [2.0]])
    m = commanded_motion(t, q, -0.5, 1.2, 6.0, 200.0)
    assert m["nonfinite"] == [1] and m["position_violations"] == [2]
    assert m["velocity_violations"][0] >= 2            # the NaN steps and the 2 rad jump
    # a paused stream (a safe stop, no commands for 1 s): the step over the pause is over its time
    t = np.array([0.0, 0.005, 0.010, 1.010, 1.015])
    q = np.array([0.0, 0.01, 0.02, 0.5, 0.51])
    m = commanded_motion(t, q, -1, 1, 6.0, 200.0)
    assert m["pauses"] == 1 and m["velocity_violations"] == [0] and m["period"] == pytest.approx(0.005)
