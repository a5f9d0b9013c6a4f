"""ProMP on real gait: learned from 30 of the 39 boys of the FDA gait data (Olshen et al. 1989,
one cycle each, 20 samples at phases 0.025 ... 0.975, hip and knee flexion in radians), judged on the
9 held-out boys. Fixed split: boy1..boy30 learn, boy31..boy39 test.

Measured with the defaults (N = 10, h = 0.25, ridge 0.01, automatic shrinkage s = 0.39):
held-out mean-trajectory RMSE 0.138 rad pooled (hip 0.159, knee 0.113) -- this is how much boys
differ from the average boy, not a fit error: the plain sample average of the 30 training cycles
does as well (0.136 rad) and the ProMP mean is within 0.009 rad of it; held-out trajectory
log-likelihoods 49.4 ... 75.6 (training cycles: mean 70.4); 86 % of held-out samples inside the
Eq. 7 +-2 sigma band.
"""
import csv

import numpy as np
import pytest

from support.gait_data import gait_file
from hexo_motion.core.promp import ProMP, fit_weights

pytestmark = pytest.mark.realdata
NUM_TRAIN = 30


@pytest.fixture(scope="module")
def boys():
    """[(phase (20,), q (20, 2) hip/knee)] in boy-number order."""
    with open(gait_file("fda_gait_39boys.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    by_boy = {}
    for r in rows:
        by_boy.setdefault(r["subject"], []).append(r)
    names = sorted(by_boy, key=lambda s: int(s.removeprefix("boy")))
    assert len(names) == 39
    out = []
    for n in names:
        rs = sorted(by_boy[n], key=lambda r: float(r["phase"]))
        out.append((np.array([float(r["phase"]) for r in rs]),
                    np.array([[float(r["hip_flexion_rad"]), float(r["knee_flexion_rad"])] for r in rs])))
    return out


@pytest.fixture(scope="module")
def model(boys):
    train = boys[:NUM_TRAIN]
    return ProMP.fit([q for _, q in train], ["hip", "knee"], phases=[z for z, _ in train],
                     metadata={"source": "fda_gait_39boys.csv boy1..boy30"})


def test_held_out_boys_have_finite_and_plausible_likelihood(model, boys):
    held_out = boys[NUM_TRAIN:]
    ll = np.array([model.trajectory_log_likelihood(z, q) for z, q in held_out])
    assert ll.shape == (9,) and np.all(np.isfinite(ll))
    weights_ll = [model.log_likelihood(fit_weights(z, q, model.basis, model.ridge)) for z, q in held_out]
    assert np.all(np.isfinite(weights_ll))
    # the model knows what a gait cycle looks like: each real cycle is far more likely than the
    # same cycle started half a stride late (knee swing peak at heel strike); measured margin >= 305
    shifted = np.array([model.trajectory_log_likelihood((z + 0.5) % 1.0, q) for z, q in held_out])
    assert np.all(ll > shifted + 100.0)


def test_held_out_mean_trajectory_rmse(model, boys):
    err = np.array([model.mean_trajectory(z) - q for z, q in boys[NUM_TRAIN:]])   # (9, 20, 2)
    rmse = np.sqrt(np.mean(err ** 2))
    assert rmse <= 0.15          # measured 0.138 rad (inter-subject spread, see module doc)
    # independent reference: the plain sample average of the training cycles (same phases)
    average = np.mean([q for _, q in boys[:NUM_TRAIN]], axis=0)
    assert np.sqrt(np.mean((model.mean_trajectory(boys[0][0]) - average) ** 2)) <= 0.015   # measured 0.009


def test_eq7_band_covers_held_out_samples(model, boys):
    z = boys[0][0]
    dist = model.distribution(z)
    inside = [np.abs(q - dist.position_mean) <= 2.0 * dist.position_std for _, q in boys[NUM_TRAIN:]]
    assert 0.75 <= np.mean(inside) <= 1.0    # measured 0.86; a Gaussian would give 0.95


def test_hip_knee_correlation_is_kept(model):
    """A full covariance: the hip-knee block is not zero (the paper's reason to model joints jointly)."""
    n = model.num_basis
    sd = np.sqrt(np.diag(model.cov_w))
    corr = model.cov_w / np.outer(sd, sd)
    assert np.abs(corr[:n, n:]).max() > 0.3     # measured 0.46 (after the automatic shrinkage)


def test_within_subject_cycles_of_different_lengths():
    """NONAN GaitPrint (200 Hz overground walking, 2 adults x 2 legs): split at heel strikes
    (partial ends dropped), learn from each leg's first 20 cycles (173-231 samples each), predict
    its later cycles. Measured held-out RMSE 0.020-0.026 rad per leg: a wearer repeats their own
    gait about 5x more closely than boys resemble each other."""
    from hexo_motion.core.cycles import split_cycles, uniform_phase

    with open(gait_file("nonan_gaitprint_timeseries.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    legs = {}
    for r in rows:
        legs.setdefault((r["subject"], r["trial"], r["side"]), []).append(r)
    assert len(legs) == 4
    for key, leg in legs.items():
        q = np.array([[float(r["hip_flexion_rad"]), float(r["knee_flexion_rad"])] for r in leg])
        cycles = split_cycles(q, np.array([int(r["heel_strike"]) for r in leg]))
        assert len(cycles) >= 40 and len({len(c) for c in cycles}) > 1
        model = ProMP.fit(cycles[:20], ["hip", "knee"])
        test = cycles[20:]
        err = np.concatenate([model.mean_trajectory(uniform_phase(len(c))) - c for c in test])
        assert np.sqrt(np.mean(err ** 2)) <= 0.03, key
        ll = [model.trajectory_log_likelihood(uniform_phase(len(c))[::4], c[::4]) for c in test]
        assert np.all(np.isfinite(ll)), key
