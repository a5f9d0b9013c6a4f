"""Gait-cycle helpers: phase conventions (heel strike z = 0, closing heel strike excluded),
splitting at heel strikes, and periodic resampling checked against analytic signals."""
import numpy as np
import pytest

from hexo_motion.core.cycles import (cycle_phases, heel_strike_indices, phase_from_times,
                                     resample_cycle, split_cycles, uniform_phase)


def test_uniform_phase_excludes_the_closing_heel_strike():
    np.testing.assert_allclose(uniform_phase(4), [0.0, 0.25, 0.5, 0.75])
    assert [len(z) for z in cycle_phases([np.zeros(3), np.zeros((5, 2))])] == [3, 5]
    with pytest.raises(ValueError, match="positive integer"):
        uniform_phase(0)


def test_phase_from_times():
    np.testing.assert_allclose(phase_from_times([10.0, 10.3, 10.9], 10.0, 11.0), [0.0, 0.3, 0.9])
    with pytest.raises(ValueError, match=r"lie in \[10.0, 11.0\)"):
        phase_from_times([10.0, 11.0], 10.0, 11.0)
    with pytest.raises(ValueError, match="after its start"):
        phase_from_times([1.0], 2.0, 2.0)
    with pytest.raises(ValueError, match="strictly increasing"):
        phase_from_times([10.2, 10.1], 10.0, 11.0)


def test_split_cycles_drops_partial_ends():
    values = np.arange(12.0)[:, None] * [1.0, -1.0]
    hs = np.zeros(12, dtype=int)
    hs[[2, 5, 9]] = 1
    cycles = split_cycles(values, hs)
    assert [c[:, 0].tolist() for c in cycles] == [[2, 3, 4], [5, 6, 7, 8]]
    same = split_cycles(values, np.array([2, 5, 9]))
    assert all(np.array_equal(a, b) for a, b in zip(cycles, same))
    assert split_cycles(values, [2, 5, 9], min_samples=4)[0][0, 0] == 5
    np.testing.assert_array_equal(heel_strike_indices(hs.astype(bool), 12), [2, 5, 9])
    with pytest.raises(ValueError, match="strictly increasing"):
        split_cycles(values, [5, 2])
    with pytest.raises(ValueError, match="11 samples, values have 12"):
        split_cycles(values, np.zeros(11, dtype=bool))


def test_resample_of_a_sine_is_accurate_and_periodic():
    # a cycle of 173 samples resampled to 150 phase steps: linear interpolation error <= h^2/8 |f''|
    T, E = 173, 150
    z = np.arange(T) / T
    cycle = np.column_stack([np.sin(2 * np.pi * z), np.cos(4 * np.pi * z)])
    out = resample_cycle(cycle, E)
    target = np.arange(E) / E
    ref = np.column_stack([np.sin(2 * np.pi * target), np.cos(4 * np.pi * target)])
    assert out.shape == (E, 2)
    np.testing.assert_allclose(out, ref, atol=(1 / T) ** 2 / 8 * (4 * np.pi) ** 2 * 1.01)
    np.testing.assert_allclose(resample_cycle(cycle[:, 0], E), out[:, 0])


def test_resample_wraps_between_last_sample_and_next_heel_strike():
    # samples at z = 0, 0.5 with values 0, 1: at z = 0.75 the value is halfway back to the first
    np.testing.assert_allclose(resample_cycle([0.0, 1.0], 4), [0.0, 0.5, 1.0, 0.5])


def test_closed_cycle_drops_the_duplicate_heel_strike():
    closed = np.array([0.0, 1.0, 2.0, 1.0, 0.3])              # last sample = the next heel strike
    np.testing.assert_allclose(resample_cycle(closed, 4, closed=True), [0.0, 1.0, 2.0, 1.0])
    z = np.array([0.0, 0.2, 0.6])
    np.testing.assert_allclose(resample_cycle([0.0, 2.0, 6.0], 5, phase=z), [0.0, 2.0, 4.0, 6.0, 3.0])


def test_resample_rejects_bad_input():
    with pytest.raises(ValueError, match="NaN"):
        resample_cycle([0.0, np.nan], 4)
    with pytest.raises(ValueError, match="num_steps"):
        resample_cycle([0.0, 1.0], 0)
    with pytest.raises(ValueError, match=r"phase has shape \(2,\), expected \(3,\)"):
        resample_cycle([0.0, 1.0, 2.0], 4, phase=[0.0, 0.5])
