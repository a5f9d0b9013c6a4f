"""The virtual wearer: normative shape vs real data, leg offset, speed -> cadence, seeds, variability."""
import collections
import csv
import math

import numpy as np
import pytest

from hexo_sim_node.gait_shape import NORMATIVE_HIP, NORMATIVE_KNEE, fit_periodic_fourier, smooth_phase_warp
from hexo_sim_node.subjects import SubjectProfile, get_subject, load_subjects, profile_from_dict
from hexo_sim_node.wearer import VirtualWearer


def _data(gait_data_dir, name):
    path = gait_data_dir / name
    if not path.is_file():
        pytest.skip(f"real gait data file {path} not found")
    return path


def _rms(a):
    return float(np.sqrt(np.mean(np.square(a))))


def _heel_strikes(wearer, leg, t1):
    return np.array([s.t_heel_strike for s in wearer.clock.strides_between(leg, 0.0, t1)])


# ------------------------------------------------------------------ shape vs real data
@pytest.mark.realdata
def test_default_profile_is_closer_to_the_real_mean_cycle_than_a_typical_individual(gait_data_dir):
    """fda_gait_39boys.csv: 39 boys, 20 phases. Measured: hip RMSE 0.045 rad and knee 0.049 rad
    after removing each curve's mean (the data's hip angle includes a ~0.3 rad pelvic-tilt
    offset, the knee ~0.1 rad more flexion: children), correlation 0.996 / 0.998. The bound is
    the data itself: the median RMSE of an individual boy's (mean-removed) curve to the mean."""
    rows = collections.defaultdict(dict)
    with open(_data(gait_data_dir, "fda_gait_39boys.csv")) as fh:
        for r in csv.DictReader(fh):
            rows[r["subject"]][float(r["phase"])] = (float(r["hip_flexion_rad"]), float(r["knee_flexion_rad"]))
    phases = np.array(sorted(next(iter(rows.values()))))
    boys = np.array([[rows[b][p] for p in phases] for b in rows])  # (39, 20, 2)
    mean = boys.mean(axis=0)
    centred = lambda x: x - x.mean()
    model = np.stack([NORMATIVE_HIP.value(phases), NORMATIVE_KNEE.value(phases)], axis=1)
    for j, name in enumerate(("hip", "knee")):
        rmse = _rms(centred(model[:, j]) - centred(mean[:, j]))
        individual = np.median([_rms(centred(b[:, j]) - centred(mean[:, j])) for b in boys])
        print(f"{name}: model vs mean {rmse:.3f} rad, median individual vs mean {individual:.3f} rad")
        assert rmse < individual
        assert np.corrcoef(model[:, j], mean[:, j])[0, 1] > 0.98
    # knee without removing the offset: children flex more, still within 0.15 rad
    assert _rms(model[:, 1] - mean[:, 1]) < 0.15


@pytest.mark.realdata
def test_default_knee_peaks_where_adults_on_a_treadmill_peak(gait_data_dir):
    """gait_signatures_phaseavg.csv able-bodied adults: swing knee peak 1.0-1.25 rad (ours 1.10)."""
    peaks = []
    with open(_data(gait_data_dir, "gait_signatures_phaseavg.csv")) as fh:
        cyc = collections.defaultdict(list)
        for r in csv.DictReader(fh):
            if r["group"] == "able_bodied":
                cyc[(r["subject"], r["speed_m_s"], r["side"])].append(float(r["knee_flexion_rad"]))
    peaks = np.array([max(v) for v in cyc.values()])
    ours = float(NORMATIVE_KNEE.value(np.linspace(0, 1, 1001)).max())
    assert np.percentile(peaks, 5) <= ours <= np.percentile(peaks, 95)


def test_normative_landmarks():
    z = np.linspace(0.0, 1.0, 1001)
    hip, knee = NORMATIVE_HIP.value(z), NORMATIVE_KNEE.value(z)
    assert hip[0] == pytest.approx(0.45, abs=0.03)
    assert hip.min() == pytest.approx(-0.2, abs=0.03) and 0.45 <= z[hip.argmin()] <= 0.56
    assert knee[0] == pytest.approx(0.09, abs=0.03)
    stance = z < 0.3
    assert knee[stance].max() == pytest.approx(0.31, abs=0.04) and 0.1 <= z[stance][knee[stance].argmax()] <= 0.2
    assert knee.max() == pytest.approx(1.1, abs=0.05) and 0.68 <= z[knee.argmax()] <= 0.76


def test_fourier_fit_recovers_a_known_series_and_derivative():
    """Eq. (17) of the paper is itself a Fourier series: the fit must reproduce it exactly."""
    z = np.linspace(0, 1, 50, endpoint=False)
    y = -np.cos(2 * np.pi * z) + np.sin(2 * np.pi * z) + np.cos(4 * np.pi * z) + np.sin(4 * np.pi * z)
    c = fit_periodic_fourier(z, y, order=4, smoothing=0.0)
    zz = np.array([0.13, 0.61])
    np.testing.assert_allclose(c.value(zz), -np.cos(2 * np.pi * zz) + np.sin(2 * np.pi * zz)
                               + np.cos(4 * np.pi * zz) + np.sin(4 * np.pi * zz), atol=1e-9)
    dy = 2 * np.pi * (np.sin(2 * np.pi * zz) + np.cos(2 * np.pi * zz)) + 4 * np.pi * (-np.sin(4 * np.pi * zz) + np.cos(4 * np.pi * zz))
    np.testing.assert_allclose(c.derivative(zz), dy, atol=1e-8)


@pytest.mark.parametrize("s", [0.56, 0.6, 0.63, 0.68])
def test_phase_warp_maps_toe_off_and_is_monotone(s):
    z = np.linspace(0, 1, 2001)
    w = np.array([smooth_phase_warp(x, s)[0] for x in z])
    assert smooth_phase_warp(s, s)[0] == pytest.approx(0.60, abs=1e-9)
    assert w[0] == 0.0 and w[-1] == pytest.approx(1.0) and np.all(np.diff(w) > 0)
    assert smooth_phase_warp(0.0, s)[1] == pytest.approx(1.0)


# ------------------------------------------------------------------ timing
def test_legs_are_half_a_cycle_apart():
    w = VirtualWearer(get_subject("normative"), seed=0)
    hs_l, hs_r = _heel_strikes(w, "left", 20.0), _heel_strikes(w, "right", 20.0)
    stride = np.diff(hs_l).mean()
    # every right strike lies half a stride after the preceding left strike
    for t in hs_r[1:-1]:
        prev = hs_l[hs_l < t].max()
        assert t - prev == pytest.approx(stride / 2, abs=1e-9)
    # and, no variability, the right leg repeats the left leg's angles half a cycle later
    for t in np.linspace(3.0, 8.0, 23):
        np.testing.assert_allclose(w.state(t + stride / 2).position[2:], w.state(t).position[:2], atol=1e-9)


def test_half_cycle_offset_holds_on_average_with_variability():
    w = VirtualWearer(get_subject("new_older_unstable"), seed=4)
    phases = [w.clock.phase("right", t)[0] for t in _heel_strikes(w, "left", 120.0)[1:]]
    assert np.mean(phases) == pytest.approx(0.5, abs=0.03)
    assert np.std(phases) > 0.01  # and it does vary


def test_speed_change_changes_cadence_as_dynamic_similarity_predicts():
    """Stride length ~ v^0.6 at a fixed leg length, so cadence ~ v^0.4: 1.6 vs 0.9 m/s -> x1.259."""
    prof = get_subject("new_speed_changes")  # 0.9 m/s during 10-18 s, 1.6 m/s during 29-38 s
    w = VirtualWearer(prof, seed=2)
    hs = _heel_strikes(w, "left", 45.0)

    def cadence(t0, t1):
        inside = hs[(hs >= t0) & (hs <= t1)]
        return 120.0 / np.diff(inside).mean()

    slow, fast = cadence(11.0, 18.0), cadence(30.5, 38.0)
    assert fast / slow == pytest.approx((1.6 / 0.9) ** 0.4, rel=0.03)
    assert w.state(15.0).speed == pytest.approx(0.9) and w.state(35.0).speed == pytest.approx(1.6)


def test_stance_fraction_and_hip_range_vary_with_speed():
    prof = get_subject("new_speed_changes")
    w = VirtualWearer(prof, seed=2)
    slow = [s for s in w.clock.strides_between("left", 11.0, 17.0)]
    fast = [s for s in w.clock.strides_between("left", 30.5, 37.0)]
    assert np.mean([s.stance_fraction for s in slow]) > np.mean([s.stance_fraction for s in fast]) + 0.01

    def hip_range(t0, t1):
        h = [w.state(t).position[0] for t in np.arange(t0, t1, 0.01)]
        return max(h) - min(h)

    assert hip_range(30.5, 37.0) > hip_range(11.0, 17.0) * 1.1


def test_same_seed_same_walk_other_seed_other_walk():
    prof = get_subject("train_2")
    a, b, c = VirtualWearer(prof, seed=7), VirtualWearer(prof, seed=7), VirtualWearer(prof, seed=8)
    # query b in a different order: lazily generated steps must not depend on it
    b.state(30.0)
    ts = np.linspace(0.0, 20.0, 57)
    pa = np.array([a.state(t).position for t in ts])
    pb = np.array([b.state(t).position for t in ts])
    pc = np.array([c.state(t).position for t in ts])
    np.testing.assert_array_equal(pa, pb)
    assert np.abs(pa - pc).max() > 0.01


def test_stride_time_variability_matches_the_profile():
    for name, cv in (("train_1", 0.015), ("new_older_unstable", 0.045)):
        w = VirtualWearer(get_subject(name), seed=1)
        d = np.diff(_heel_strikes(w, "left", 300.0))
        measured = d.std() / d.mean()
        # a stride is two steps: CV(sum of 2 iid) = CV / sqrt(2), irregular steps add to it
        assert measured >= cv / math.sqrt(2) * 0.8, (name, measured)
        assert measured <= cv * 3.0, (name, measured)
    w_unstable = VirtualWearer(get_subject("new_older_unstable"), seed=1)
    assert sum(s.irregular for s in w_unstable.clock.strides_between("left", 0.0, 300.0)) >= 5


def test_velocity_is_the_derivative_of_position():
    w = VirtualWearer(get_subject("new_short_light"), seed=3)
    dt = 1e-5
    for t in np.linspace(2.0, 12.0, 41):
        st = w.state(t)
        if np.any(np.abs(t - st.heel_strike_time) < 2 * dt):
            continue
        num = (w.state(t + dt).position - w.state(t - dt).position) / (2 * dt)
        np.testing.assert_allclose(st.velocity, num, atol=2e-3)


@pytest.mark.parametrize("name", sorted(load_subjects()))
def test_every_profile_walks_plausibly(name):
    w = VirtualWearer(get_subject(name), seed=5)
    pos = np.array([w.state(t).position for t in np.arange(0.0, 40.0, 0.01)])
    hip, knee = pos[:, [0, 2]], pos[:, [1, 3]]
    assert -0.45 < hip.min() and hip.max() < 0.85
    assert -0.005 < knee.min() and knee.max() < 1.45
    assert 0.45 < np.ptp(hip) and 0.75 < np.ptp(knee)
    cad = w.state(20.0).cadence
    assert 80 < cad < 140


def test_bad_profile_fields_are_named():
    with pytest.raises(ValueError, match="unknown field.*hieght_m"):
        profile_from_dict("x", {"hieght_m": 1.7})
    with pytest.raises(ValueError, match="strictly increasing"):
        profile_from_dict("x", {"speed_schedule": [[0, 1.0], [0, 1.2]]})
    with pytest.raises(KeyError, match="available"):
        get_subject("nobody")


def test_speed_schedule_interpolates():
    p = SubjectProfile(name="p", speed_schedule=((0.0, 1.0), (10.0, 1.5)))
    assert p.speed_at(-1) == 1.0 and p.speed_at(5.0) == pytest.approx(1.25) and p.speed_at(99) == 1.5
