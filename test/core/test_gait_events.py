"""Heel-strike / toe-off detection on synthetic signals whose events are known in closed form.

Force: trapezoidal loads (linear ramps of known length) at known contact times; the expected
strike is where the ramp crosses the low threshold, t_contact + off_fraction * ramp (hand
computation). Gyro: a piecewise waveform built from known zero crossings and extrema; the expected
strike is the midpoint rule evaluated on the analytic features. The validator is checked case by
case against hand-made strike sequences.
"""
import math

import numpy as np
import pytest

from hexo_motion.core.cycle_segmentation import cycles_from_events, heel_strikes, toe_offs
from hexo_motion.core.cycle_validation import StrikeValidator
from hexo_motion.core.event_scoring import match_events
from hexo_motion.core.gait_event import GaitEvent
from hexo_motion.core.gait_event_detection import (ForceEventDetector, GyroEventDetector, LegEventTracker,
                                                   detect_force_events, detect_gyro_events)

FS = 500.0
BW = 750.0
RAMP = 0.04


def contact_times(n_cycles=12, period=1.0, jitter=0.03, stance=0.62, seed=1):
    rng = np.random.default_rng(seed)
    durations = period + rng.uniform(-jitter, jitter, n_cycles)
    hs = 0.5 + np.r_[0.0, np.cumsum(durations)]
    to = hs[:-1] + stance * durations
    return hs, to


def trapezoid_load(t, hs, to, weight=BW, ramp=RAMP, peak=1.0):
    """Load rising linearly over `ramp` from each contact start, falling over `ramp` to each end."""
    load = np.zeros_like(t)
    for a, b in zip(hs, to):
        up = np.clip((t - a) / ramp, 0.0, 1.0)
        down = np.clip((b - t) / ramp, 0.0, 1.0)
        inside = (t >= a) & (t <= b)
        load[inside] = weight * peak * np.minimum(up, down)[inside]
    return load


def test_force_strikes_and_toe_offs_at_the_low_threshold_crossing():
    fs = 200.0  # coarse sampling: only the interpolated crossing is within 1.5 ms of the truth
    hs, to = contact_times()
    t = np.arange(0.0, hs[-1] - 0.05, 1.0 / fs)
    rng = np.random.default_rng(0)
    load = trapezoid_load(t, hs[:-1], to) + rng.normal(0.0, 0.005 * BW, t.size)
    events = detect_force_events(t, load, leg="left", body_weight=BW)
    got_hs, got_to = heel_strikes(events), toe_offs(events)
    # Independent expectation: the 5 % crossing of a linear ramp, 0.05 * RAMP after the contact
    # start and before its end. Noise of 0.5 % BW on a 18.75 kN/s ramp moves it by ~0.2 ms, and
    # interpolating across the ramp's kink by < 0.5 ms; without interpolation it would be 0..5 ms.
    np.testing.assert_allclose(got_hs, hs[:-1] + 0.05 * RAMP, atol=1.5e-3)
    np.testing.assert_allclose(got_to, to - 0.05 * RAMP, atol=1.5e-3)
    strikes = [e for e in events if e.is_heel_strike]
    assert all(e.accepted for e in strikes)
    assert not strikes[0].cycle_valid and all(e.cycle_valid for e in strikes[1:])
    np.testing.assert_allclose([e.cycle_duration for e in strikes[1:]], np.diff(hs[:-1]), atol=3e-3)
    # Detected when the load passes 20 % BW: 0.2 * RAMP after the contact start (latency).
    lat = np.array([e.detected_at - e.time for e in strikes])
    assert np.all(lat > 0) and np.all(lat < 0.2 * RAMP + 1.0 / fs)


def test_swing_noise_below_hysteresis_gives_no_events():
    t = np.arange(0.0, 5.0, 1.0 / FS)
    rng = np.random.default_rng(3)
    # Noise up to ~15 % BW peaks (3 % sigma) crosses the 5 % level often but never reaches 20 %.
    load = np.clip(rng.normal(0.0, 0.03 * BW, t.size), -0.15 * BW, 0.15 * BW)
    assert detect_force_events(t, load, leg="right", body_weight=BW) == []


def test_bounce_inside_refractory_time_is_rejected_with_a_reason():
    hs, to = contact_times(n_cycles=6)
    t = np.arange(0.0, hs[-1] - 0.05, 1.0 / FS)
    load = trapezoid_load(t, hs[:-1], to)
    k = 2  # heel bounce: 60 ms after the third strike the load drops to zero for 20 ms
    load[(t > hs[k] + 0.06) & (t < hs[k] + 0.08)] = 0.0
    events = detect_force_events(t, load, leg="left", body_weight=BW)
    rejected = [e for e in events if not e.accepted]
    assert [e.type for e in rejected] == ["toe_off", "heel_strike"]
    assert "bounce" in rejected[0].reason
    assert "refractory" in rejected[1].reason and "double strike" in rejected[1].reason
    assert rejected[1].time == pytest.approx(hs[k] + 0.08, abs=2 / FS)
    np.testing.assert_allclose(heel_strikes(events), hs[:-1] + 0.05 * RAMP, atol=1.5 / FS)


def test_missed_strike_flags_the_double_length_cycle():
    hs, to = contact_times(n_cycles=10, jitter=0.0)
    t = np.arange(0.0, hs[-1] - 0.05, 1.0 / FS)
    keep = np.ones(len(to), dtype=bool)
    keep[6] = False                     # the shoe sees nothing during the 7th stance
    load = trapezoid_load(t, hs[:-1][keep], to[keep])
    strikes = [e for e in detect_force_events(t, load, leg="left", body_weight=BW) if e.is_heel_strike]
    assert len(strikes) == len(hs) - 2
    bad = [e for e in strikes if e.accepted and not e.cycle_valid][1:]   # [0] is the first strike
    assert len(bad) == 1
    assert bad[0].cycle_duration == pytest.approx(2.0, abs=0.01)
    assert "missed" in bad[0].reason
    assert bad[0].time == pytest.approx(hs[7] + 0.05 * RAMP, abs=2 / FS)
    # The strike after it closes a normal cycle again.
    after = strikes[strikes.index(bad[0]) + 1]
    assert after.cycle_valid and after.cycle_duration == pytest.approx(1.0, abs=0.01)


def test_auto_calibrated_weight_matches_the_known_weight():
    hs, to = contact_times()
    t = np.arange(0.0, hs[-1] - 0.05, 1.0 / FS)
    rng = np.random.default_rng(5)
    load = trapezoid_load(t, hs[:-1], to, peak=1.1) + rng.normal(0.0, 0.01 * BW, t.size)
    det = ForceEventDetector("left")                     # weight unknown
    auto = []
    for ti, li in zip(t, load):
        auto += det.update(ti, li)
    known = detect_force_events(t, load, leg="left", body_weight=BW)
    # Stance peaks are 1.1 BW (+ noise), the calibration divides by peak_load_ratio = 1.1.
    assert det.calibrated and det.weight == pytest.approx(BW, rel=0.05)
    # The first contact runs on the bootstrap thresholds; every later strike agrees within 1 sample.
    np.testing.assert_allclose(heel_strikes(auto)[1:], heel_strikes(known)[1:], atol=1.5 / FS)
    assert len(heel_strikes(auto)) == len(heel_strikes(known))


def test_heel_and_forefoot_are_summed():
    hs, to = contact_times(n_cycles=4, jitter=0.0)
    t = np.arange(0.0, hs[-1] - 0.05, 1.0 / FS)
    load = trapezoid_load(t, hs[:-1], to)
    split = detect_force_events(t, 0.3 * load, 0.7 * load, leg="right", body_weight=BW)
    total = detect_force_events(t, load, leg="right", body_weight=BW)
    np.testing.assert_allclose(heel_strikes(split), heel_strikes(total))


def test_recording_that_starts_loaded_reports_no_first_strike():
    t = np.arange(0.0, 3.0, 1.0 / FS)
    hs = np.array([-0.2, 1.0, 2.0])
    load = trapezoid_load(t, hs, hs + 0.6)
    events = detect_force_events(t, load, leg="left", body_weight=BW)
    np.testing.assert_allclose(heel_strikes(events), [1.0 + 0.05 * RAMP, 2.0 + 0.05 * RAMP], atol=1.5 / FS)
    assert toe_offs(events)[0] == pytest.approx(0.4 - 0.05 * RAMP, abs=1.5 / FS)


# ----------------------------------------------------------------------------- validator
def judge(times, **params):
    v = StrikeValidator(**params)
    return [v.check(t) for t in times]


def test_validator_cases_by_hand():
    res = judge([0.0, 1.0, 2.0, 3.0, 3.2, 4.0, 5.0, 5.45, 6.0, 8.0, 9.0, 13.0])
    acc = [r[0] for r in res]
    valid = [r[1] for r in res]
    assert acc == [True, True, True, True, False, True, True, False, True, True, True, True]
    assert "refractory" in res[4][3]                    # 0.2 s after the previous strike
    assert "spurious" in res[7][3]                      # 0.45 s = 0.45x the 1.0 s median
    assert "missed" in res[9][3] and not valid[9]       # 2.0 s = 2x the median
    assert valid[10]                                    # back to 1.0 s
    assert "longer than the maximum" in res[11][3] and not valid[11]
    # The rejected strikes did not move the anchor: 4.0 and 6.0 close 1.0 s cycles.
    assert res[5][2] == pytest.approx(1.0) and res[8][2] == pytest.approx(1.0)


def test_validator_relative_checks_wait_for_three_cycles():
    # Gait initiation: one long (but < max) cycle first must not make the normal ones "spurious".
    res = judge([0.0, 2.5, 3.5, 4.5, 5.5])
    assert all(r[0] and r[1] for r in res[1:])
    assert StrikeValidator().check(0.0)[3].startswith("first strike")


def test_validator_accepts_a_sustained_slowdown_as_a_new_cadence():
    times = np.cumsum([0.0] + [1.0] * 5 + [1.7] * 4)
    res = judge(times)
    flags = [(r[0], r[1]) for r in res[6:]]
    # The first 1.7 s cycle looks like a missed strike; the second agrees with it: new regime.
    assert flags[0] == (True, False) and "missed" in res[6][3]
    assert flags[1] == (True, True) and "cadence change" in res[7][3]
    assert flags[2:] == [(True, True), (True, True)]


@pytest.mark.parametrize("params, message", [
    ({"min_cycle_s": 2.0, "max_cycle_s": 1.0}, "min_cycle_s"),
    ({"refractory_s": -1.0}, "refractory_s"),
    ({"missed_ratio": 0.9}, "missed_ratio"),
    ({"history": 0}, "history"),
])
def test_validator_bad_parameters(params, message):
    with pytest.raises(ValueError, match=message):
        StrikeValidator(**params)


def test_detector_bad_parameters():
    with pytest.raises(ValueError, match="leg"):
        ForceEventDetector("X", body_weight=BW)
    with pytest.raises(ValueError, match="off_fraction"):
        ForceEventDetector("left", body_weight=BW, on_fraction=0.1, off_fraction=0.2)
    with pytest.raises(ValueError, match="body_weight"):
        ForceEventDetector("left", body_weight=-3.0)
    with pytest.raises(ValueError, match="sign"):
        GyroEventDetector("left", sign=2)
    with pytest.raises(ValueError, match="strictly increasing"):
        detect_force_events([0.0, 0.0, 0.1], [0.0, 1.0, 2.0], body_weight=BW)
    with pytest.raises(ValueError, match="shape"):
        detect_gyro_events([0.0, 0.1, 0.2], [0.0, 1.0])


# ----------------------------------------------------------------------------- gyroscope
def foot_rate_cycle(t, t0, period, amp):
    """One synthetic foot sagittal-rate cycle starting at heel strike t0 (fractions of the period).

    stance 0..0.10 loading dip (min -0.5 amp at 0.05), flat to 0.45, push-off dip (min -1.2 amp at
    0.55), swing lobe (half sine, +amp) from 0.62 to 0.96, landing dip from 0.96 (min -0.6 amp at
    1.02 = next cycle 0.02). Returns (rate, features) with the analytic feature times."""
    u = (t - t0) / period
    r = np.zeros_like(t)
    m = (u >= 0.45) & (u < 0.62)
    r[m] = -1.2 * amp * np.sin(np.pi * (u[m] - 0.45) / 0.17)
    m = (u >= 0.62) & (u < 0.96)
    r[m] = amp * np.sin(np.pi * (u[m] - 0.62) / 0.34)
    m = (u >= 0.96) & (u < 1.08)
    r[m] = -0.6 * amp * np.sin(np.pi * (u[m] - 0.96) / 0.12)
    feats = {"zc": t0 + 0.96 * period, "dip": t0 + 1.02 * period,
             "push_min": t0 + 0.535 * period, "zc_up": t0 + 0.62 * period}
    return r, feats


def synthetic_walk(periods, amps, fs=200.0):
    starts = 0.3 + np.r_[0.0, np.cumsum(periods[:-1])]
    t = np.arange(0.0, starts[-1] + periods[-1] + 0.5, 1.0 / fs)
    rate = np.zeros_like(t)
    feats = []
    for t0, p, a in zip(starts, periods, amps):
        r, f = foot_rate_cycle(t, t0, p, a)
        rate += r
        feats.append(f)
    return t, rate, feats


def test_gyro_strike_is_the_midpoint_of_zero_crossing_and_landing_dip():
    periods = np.array([1.05, 1.0, 0.98, 1.1, 1.02, 0.95, 1.0, 1.04])
    amps = np.array([5.0, 5.5, 4.8, 5.2, 2.6, 2.4, 2.5, 2.7])  # amplitude halves mid-walk
    t, rate, feats = synthetic_walk(periods, amps)
    events = detect_gyro_events(t, rate, leg="right", smoothing_s=0.0)
    expected = np.array([0.5 * (f["zc"] + f["dip"]) for f in feats])
    got = heel_strikes(events)
    # The sinusoidal dip has its minimum exactly at its analytic centre: error < 1 sample.
    np.testing.assert_allclose(got, expected, atol=1.0 / 200.0)
    # Toe-off: midpoint of the push-off minimum and the rise through zero.
    to_expected = np.array([0.5 * (f["push_min"] + f["zc_up"]) for f in feats])
    np.testing.assert_allclose(toe_offs(events), to_expected, atol=1.0 / 200.0)


def test_gyro_smoothing_delay_is_compensated():
    periods = np.full(6, 1.0)
    t, rate, feats = synthetic_walk(periods, np.full(6, 5.0))
    expected = np.array([0.5 * (f["zc"] + f["dip"]) for f in feats])
    got = heel_strikes(detect_gyro_events(t, rate, smoothing_s=0.04))
    np.testing.assert_allclose(got, expected, atol=2.0 / 200.0)


def test_gyro_ignores_impact_ringing_and_terminal_swing_hesitation():
    periods = np.full(8, 1.0)
    t, rate, feats = synthetic_walk(periods, np.full(8, 5.0))
    for f in feats:
        # Ringing: a 20 ms spike to +1.5x amplitude 40 ms after the landing dip.
        rate[(t > f["dip"] + 0.04) & (t < f["dip"] + 0.06)] = 7.5
    events = detect_gyro_events(t, rate, smoothing_s=0.0)
    expected = np.array([0.5 * (f["zc"] + f["dip"]) for f in feats])
    np.testing.assert_allclose(heel_strikes(events), expected, atol=1.0 / 200.0)
    assert all(e.accepted for e in events)
    # Hesitation: the rate dips shallowly (-0.1 amp) and comes back up before the real landing;
    # the strike must use the real (later) zero crossing.
    t2, rate2, feats2 = synthetic_walk(periods, np.full(8, 5.0))
    for f in feats2:
        m = (t2 > f["zc"] - 0.08) & (t2 < f["zc"] - 0.06)
        rate2[m] = -0.5
    got = heel_strikes(detect_gyro_events(t2, rate2, smoothing_s=0.0))
    np.testing.assert_allclose(got, [0.5 * (f["zc"] + f["dip"]) for f in feats2], atol=1.0 / 200.0)


def test_gyro_sign_flips_a_reversed_sensor():
    t, rate, feats = synthetic_walk(np.full(5, 1.0), np.full(5, 4.0))
    a = heel_strikes(detect_gyro_events(t, rate))
    b = heel_strikes(detect_gyro_events(t, -rate, sign=-1))
    np.testing.assert_allclose(a, b)
    assert len(a) == 5


# ----------------------------------------------------------------------------- fusion
def test_tracker_uses_force_and_falls_back_to_gyro_without_double_counting():
    periods = np.full(10, 1.0)
    t, rate, feats = synthetic_walk(periods, np.full(10, 5.0))
    strikes = np.array([0.5 * (f["zc"] + f["dip"]) for f in feats])
    load = trapezoid_load(t, strikes, strikes + 0.6)
    load[(t > 4.4) & (t < 7.4)] = np.nan            # shoe signal lost for three cycles
    tracker = LegEventTracker("left", ForceEventDetector("left", body_weight=BW),
                              GyroEventDetector("left", smoothing_s=0.0))
    events = []
    for ti, li, ri in zip(t, load, rate):
        events += tracker.update(ti, heel=li, gyro_rate=ri)
    hs = [e for e in events if e.is_heel_strike and e.accepted]
    sources = [e.source for e in hs]
    assert "gyro" in sources and sources[0] == "force" and sources[-1] == "force"
    got = np.array([e.time for e in hs])
    assert len(got) == len(strikes)                   # every strike exactly once
    np.testing.assert_allclose(got, strikes, atol=0.01)
    assert all(e.cycle_valid for e in hs[1:])
    with pytest.raises(ValueError, match="needs"):
        LegEventTracker("left")


def test_match_events_by_hand():
    m = match_events([0.98, 2.05, 2.10, 5.0], [1.0, 2.0, 3.0], 0.1)
    np.testing.assert_allclose(m.errors_s, [-0.02, 0.05])
    assert list(m.matched_reference) == [0, 1] and list(m.unmatched_reference) == [2]
    assert list(m.unmatched_detected) == [2, 3]
    assert m.mae_s == pytest.approx(0.035)


def test_event_is_a_value_object():
    e = GaitEvent(1.0, "left", "heel_strike")
    assert e.is_heel_strike and e.accepted and math.isnan(e.cycle_duration)
    with pytest.raises(Exception):
        e.time = 2.0


def test_cycles_from_events_keep_the_validator_verdicts():
    hs, to = contact_times(n_cycles=10, jitter=0.0)
    t = np.arange(0.0, hs[-1] - 0.05, 1.0 / FS)
    keep = np.ones(len(to), dtype=bool)
    keep[4] = False                                      # missed stance -> one 2 s cycle
    events = detect_force_events(t, trapezoid_load(t, hs[:-1][keep], to[keep]), leg="right", body_weight=BW)
    cycles = cycles_from_events(events)
    assert len(cycles) == keep.sum() - 1                 # between consecutive accepted strikes
    assert [c.valid for c in cycles] == [True] * 3 + [False] + [True] * (len(cycles) - 4)
    assert cycles[3].duration == pytest.approx(2.0, abs=0.01) and "missed" in cycles[3].reason
    assert all(c.leg == "right" for c in cycles) and cycles_from_events(events, leg="left") == []


def test_tracker_switches_to_gyro_when_the_shoe_reads_a_stuck_zero():
    periods = np.full(14, 1.0)
    t, rate, feats = synthetic_walk(periods, np.full(14, 5.0))
    strikes = np.array([0.5 * (f["zc"] + f["dip"]) for f in feats])     # 1.29, 2.29, ...
    load = trapezoid_load(t, strikes, strikes + 0.6)
    load[t > 5.5] = 0.0                               # finite but dead from 5.5 s on
    tracker = LegEventTracker("right", ForceEventDetector("right", body_weight=BW),
                              GyroEventDetector("right", smoothing_s=0.0), force_silence_s=1.2,
                              silent_strikes=1)
    events, sources = [], []
    for ti, li, ri in zip(t, load, rate):
        events += tracker.update(ti, heel=li, gyro_rate=ri)
        sources.append(tracker.source)
    got = np.array([e.time for e in events if e.is_heel_strike and e.accepted])
    # The strike at 6.29 s is seen only by the shadow gyroscope; 1.2 s after the last force strike
    # (5.29 s) the gyroscope is in charge, so every strike from 7.29 s on is reported once, and
    # the 2 s cycle 5.29 -> 7.29 is flagged as containing a missed strike.
    assert sources[0] == "force" and sources[-1] == "gyro"
    np.testing.assert_allclose(got[got < 6.0], strikes[strikes < 6.0], atol=0.01)
    np.testing.assert_allclose(got[got > 6.0], strikes[strikes > 7.0], atol=0.01)
    flagged = [e for e in events if e.is_heel_strike and e.accepted and not e.cycle_valid]
    assert len(flagged) == 2 and "missed" in flagged[1].reason          # [0] is the first strike
    assert flagged[1].cycle_duration == pytest.approx(2.0, abs=0.01)
