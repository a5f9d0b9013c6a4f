"""The gait readers and the event detectors on the REAL data in ../shared/data/gait (skipped when
absent). Bounds are the measured values (hexo-gait-validate, see the report there) with margin:

IPOL foot IMU, gyro detector, 100 ms matching: heel strike MAE 14.3 ms over all 104 trial-sides
(13.0 ms on the 40 with an intact time base), detection 86 % (91 %), toe-off MAE 11.3 ms.
NONAN: force detector on the contact-derived load 1.4 ms, foot pitch rate 3.7 ms, 100 % detected.
Loader checks compare with the csv module reading the same rows (an independent parser) and with
the counts stated in the data README.
"""
import csv
import gzip
import io

import numpy as np
import pytest

from support.gait_data import gait_file
from hexo_motion.bench import gait_detection as bench
from hexo_motion.datasets import gait_data as gd

realdata = pytest.mark.realdata


# ----------------------------------------------------------------------------- loaders
@realdata
def test_ipol_loaders_match_the_csv_rows():
    raw = gd.load_ipol_raw(gait_file(gd.IPOL_RAW_FILE))
    ann = gd.load_ipol_events(gait_file(gd.IPOL_EVENTS_FILE))
    assert len(raw) == len(ann) == 104                           # 9 subjects, both feet
    assert sum(len(a.heel_strike_sample) for a in ann.values()) == 1841
    assert {k[0] for k in raw} == {str(i) for i in range(1, 10)}
    with io.TextIOWrapper(gzip.open(gait_file(gd.IPOL_RAW_FILE)), encoding="utf-8") as fh:
        rows = [r for _, r in zip(range(6000), csv.DictReader(fh))]
    first = [r for r in rows if (r["subject"], r["trial"], r["side"]) == ("1", "1", "R")]
    trial = raw[("1", 1, "right")]
    assert first, "expected subject 1 trial 1 R in the first rows"
    for r in first[:50]:
        i = int(r["sample"])
        assert trial.sample[i] == i
        np.testing.assert_allclose(trial.gyr[i], [float(r["gyr_x"]), float(r["gyr_y"]), float(r["gyr_z"])])
        np.testing.assert_allclose(trial.acc[i], [float(r["acc_x"]), float(r["acc_y"]), float(r["acc_z"])])
    assert trial.rate_hz == pytest.approx(100.0)
    steps = ann[("1", 1, "left")]
    assert steps.toe_off_sample[0] == 527 and steps.heel_strike_sample[0] == 574
    assert steps.age == 49 and steps.height_cm == 175.0
    assert np.all(steps.toe_off_sample < steps.heel_strike_sample)
    # Standing still before walking: the gyroscope offset is small (below 0.05 rad/s).
    bias = gd.estimate_still_offset(trial.gyr, trial.rate_hz)
    assert bias.shape == (3,) and np.all(np.abs(bias) < 0.05)


@realdata
def test_nonan_loader_and_partial_cycles():
    recs = gd.load_nonan(gait_file(gd.NONAN_FILE))
    assert sorted(recs) == [("gaitprint_healthy_middle", 1, "left"), ("gaitprint_healthy_middle", 1, "right"),
                            ("gaitprint_healthy_young", 1, "left"), ("gaitprint_healthy_young", 1, "right")]
    for rec in recs.values():
        assert rec.rate_hz == pytest.approx(200.0) and len(rec.time_s) == 10000
        assert np.isnan(rec.speed_m_s)
        hs = rec.heel_strike_indices
        # heel_strike marks the first sample of each contact (README): contact rises there.
        assert np.all(rec.contact[hs]) and np.all(~rec.contact[hs[hs > 0] - 1])
        cycles = rec.cycles()
        assert len(cycles) == len(hs) - 1 and 43 <= len(cycles) <= 56     # README: 43-56 per leg
        durations = np.diff(rec.time_s[hs])
        assert 0.85 <= durations.min() and durations.max() <= 1.2        # README: stride 0.89-1.13 s
        # Samples before the first strike are a partial cycle: never part of a complete one.
        assert cycles[0][0] == hs[0] > 0
        stance = np.mean([rec.contact[a:b].mean() for a, b in cycles])
        assert 0.55 < stance < 0.65                                       # README: stance ~60 %


@realdata
def test_phase_averaged_loaders():
    sig = gd.load_gait_signatures(gait_file(gd.GAIT_SIGNATURES_FILE))
    assert len(sig) == (4 + 3) * 6 * 2
    groups = {c.group for c in sig.values()}
    assert groups == {"able_bodied", "stroke"}
    for c in sig.values():
        assert len(c.phase) == 100 and np.all(np.diff(c.phase) > 0) and c.phase[0] == 0.0
    speeds = sorted({c.speed_m_s for c in sig.values() if c.group == "stroke"})
    assert speeds[0] == pytest.approx(0.35) and speeds[-1] == pytest.approx(0.7)
    boys = gd.load_fda_boys(gait_file(gd.FDA_BOYS_FILE))
    assert len(boys) == 39
    for c in boys.values():
        np.testing.assert_allclose(c.phase, 0.025 + 0.05 * np.arange(20), atol=1e-9)


def test_bad_file_errors_name_the_problem(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("subject,trial,side,time_s\nA,1,L,0.0\n")
    with pytest.raises(ValueError, match="missing column"):
        gd.load_nonan(bad)
    bad.write_text("subject,trial,side,toe_off_sample,heel_strike_sample,toe_off_s,heel_strike_s,age,height_cm\n"
                   "1,1,L,50,40,0.5,0.4,30,170\n")
    with pytest.raises(ValueError, match="not before heel-strike"):
        gd.load_ipol_events(bad)
    bad.write_text("subject,trial,side,toe_off_sample,heel_strike_sample,toe_off_s,heel_strike_s,age,height_cm\n"
                   "1,1,X,40,50,0.4,0.5,30,170\n")
    with pytest.raises(ValueError, match="side"):
        gd.load_ipol_events(bad)
    bad.write_text("subject,trial,side,toe_off_sample,heel_strike_sample,toe_off_s,heel_strike_s,age,height_cm\n"
                   "1,1,L,forty,50,0.4,0.5,30,170\n")
    with pytest.raises(ValueError, match="row 2 column 'toe_off_sample'"):
        gd.load_ipol_events(bad)
    with pytest.raises(FileNotFoundError):
        gd.load_nonan(tmp_path / "absent.csv")


# ----------------------------------------------------------------------------- detection
@pytest.fixture(scope="module")
def ipol(gait_data_dir):
    gait_file(gd.IPOL_RAW_FILE)
    gait_file(gd.IPOL_EVENTS_FILE)
    return bench.evaluate_ipol(gait_data_dir)


@realdata
def test_ipol_gyro_heel_strike_timing_and_detection(ipol):
    hs = ipol["heel_strike"]
    assert ipol["trial_sides"]["all"] == 104
    assert hs["all"]["n_reference"] > 1700
    # Target of issue 4: MAE <= 20 ms.
    assert hs["all"]["mae_ms"] <= 18.0
    assert hs["intact_time_base"]["mae_ms"] <= 16.0
    assert hs["all"]["median_abs_ms"] <= 12.0
    assert hs["all"]["detection_rate"] >= 0.82
    assert hs["intact_time_base"]["detection_rate"] >= 0.87
    # False positives inside annotated walking bouts (U-turn gaps not scored).
    assert hs["intact_time_base"]["false_positives"] <= 0.07 * hs["intact_time_base"]["n_reference"]
    for subject, s in ipol["per_subject"].items():
        assert s["mae_ms"] <= 25.0, subject
        assert s["detection_rate"] >= 0.70, subject


@realdata
def test_ipol_gyro_toe_off_timing(ipol):
    to = ipol["toe_off"]["all"]
    assert to["mae_ms"] <= 15.0 and to["detection_rate"] >= 0.83


@pytest.fixture(scope="module")
def nonan(gait_data_dir):
    gait_file(gd.NONAN_FILE)
    return bench.evaluate_nonan(gait_data_dir)


@realdata
def test_nonan_force_detector_on_the_contact_load(nonan):
    for name in ("force_known_weight", "force_auto_weight"):
        hs, to = nonan[name]["heel_strike"], nonan[name]["toe_off"]
        assert hs["detection_rate"] == 1.0 and hs["false_positives"] == 0, name
        assert hs["mae_ms"] <= 4.0 and to["mae_ms"] <= 4.0, name
        assert to["detection_rate"] == 1.0, name
        assert nonan[name]["strikes_rejected"] == 0, name
        # Only the first strike of each of the 4 recordings lacks a previous cycle.
        assert nonan[name]["cycles_flagged_invalid"] == 4, name


@realdata
def test_nonan_kinematic_detector_on_the_foot_pitch_rate(nonan):
    foot = nonan["gyro_foot_pitch_rate"]
    assert foot["heel_strike"]["detection_rate"] >= 0.99 and foot["heel_strike"]["false_positives"] == 0
    assert foot["heel_strike"]["mae_ms"] <= 8.0
    assert foot["toe_off"]["mae_ms"] <= 20.0
    # Why the midpoint rule: either feature alone is ~30 ms off on the foot (early / late).
    for rule in ("zero_crossing", "landing_peak"):
        alone = nonan[f"gyro_foot_pitch_rate_{rule}"]["heel_strike"]
        assert alone["mae_ms"] > 3 * foot["heel_strike"]["mae_ms"], rule
    # The shank is a poorer strike sensor (measured 26 ms): kept as a bound, documented.
    shank = nonan["gyro_shank_pitch_rate"]
    assert shank["heel_strike"]["detection_rate"] >= 0.99 and shank["heel_strike"]["mae_ms"] <= 35.0


@realdata
def test_phase_tracking_numbers(gait_data_dir):
    res = bench.evaluate_phase(gait_data_dir)
    assert res["speed_step_1.0s_to_0.8s"]["median3"] == 2
    assert res["speed_step_0.8s_to_1.2s"]["median3"] == 2
    # Real strides of two subjects back to back (1.13 s -> 0.89 s): followed in 2 cycles too.
    assert res["nonan_real_cadence_step"]["median3"] == 2
    assert res["nonan_real_cadence_step"]["ewma0.5"] in (2, 3)
    pred = res["nonan_prediction"]["median3"]
    # Real strides vary by a few %: the predicted cycle is within 5 % (p95) of the actual one.
    assert pred["duration_error_p95_pct"] <= 5.0
    assert 0.9 <= pred["phase_at_strike_min"] and pred["phase_at_strike_max"] <= 1.1
