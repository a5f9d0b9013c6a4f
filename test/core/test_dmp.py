"""Rhythmic DMP: closed-form transient, LWR fit of a sine, exact linear response, DMP policy."""
import numpy as np
import pytest

from hexo_motion.core.dmp import DMPState, RhythmicDMP, periodic_derivatives
from hexo_motion.core.policies import DMPPolicy, ProMPPolicy, TrackingTask, phase_grid


def test_zero_forcing_matches_critically_damped_closed_form():
    """f = 0: tau^2 y'' + alpha tau y' + alpha beta (y - g) = 0, beta = alpha/4 -> double root
    s = -alpha/(2 tau): y - g = (c1 + c2 t) exp(s t), c1 = y0 - g, c2 = z0/tau - s c1."""
    dmp = RhythmicDMP(5, substeps=200)
    st = DMPState(goal=0.3, y0=1.0, z0=-0.05)
    e = 100
    y = dmp.integrate(np.zeros(5), st, e)
    t = np.arange(e) / e * dmp.period
    s = -dmp.alpha_z / (2 * dmp.tau)
    c1 = st.y0 - st.goal
    c2 = st.z0 / dmp.tau - s * c1
    np.testing.assert_allclose(y, st.goal + (c1 + c2 * t) * np.exp(s * t), atol=5e-3)
    # at rest on the anchor it stays there
    np.testing.assert_allclose(dmp.integrate(np.zeros(5), DMPState(0.3, 0.3, 0.0), e), 0.3)


def test_periodic_derivatives_of_sine():
    e = 200
    t = np.arange(e) / e
    d1, d2 = periodic_derivatives(np.sin(2 * np.pi * t), 1.0 / e)
    np.testing.assert_allclose(d1, 2 * np.pi * np.cos(2 * np.pi * t), atol=2e-3 * 2 * np.pi)
    np.testing.assert_allclose(d2, -(2 * np.pi) ** 2 * np.sin(2 * np.pi * t), atol=2e-3 * (2 * np.pi) ** 2)


@pytest.mark.parametrize("n,bound", [(20, 0.02), (30, 0.012)])  # measured 0.0145 and 0.0095
def test_lwr_fit_recovers_sine(n, bound):
    z = phase_grid(150)
    target = np.sin(2 * np.pi * z)
    pol = DMPPolicy.from_trajectory(target, num_basis=n)
    r = TrackingTask(target).rmse(pol.trajectory(pol.initial_parameters))
    assert r < bound
    # more kernels fit better (a sanity check on the LWR, not a tuned number)
    coarse = DMPPolicy.from_trajectory(target, num_basis=5)
    assert TrackingTask(target).rmse(coarse.trajectory(coarse.initial_parameters)) > r


def test_linear_response_equals_integration():
    dmp = RhythmicDMP(12)
    w, st = dmp.fit(np.cos(2 * np.pi * phase_grid(90)) + 0.2)
    a, b = dmp.linear_response(st, 90)
    rng = np.random.default_rng(0)
    ws = w + rng.standard_normal((4, 12)) * 30
    np.testing.assert_allclose(ws @ a.T + b, dmp.integrate(ws, st, 90), atol=1e-9)


def test_policies_share_the_rollout_interface():
    z = phase_grid(60)
    traj = np.stack([np.sin(2 * np.pi * z), 0.5 * np.cos(2 * np.pi * z)])
    for pol in (ProMPPolicy.from_trajectory(traj, 8, 0.3), DMPPolicy.from_trajectory(traj, 15)):
        assert pol.num_params == 2 * pol.num_basis
        cand = pol.initial_parameters + np.random.default_rng(1).standard_normal((5, pol.num_params))
        q = pol.rollouts(cand).copy()
        assert q.shape == (5, 2, 60)
        np.testing.assert_allclose(q[3], pol.trajectory(cand[3]))
        assert pol.basis_values.shape == (60, pol.num_basis)
        with pytest.raises(ValueError, match="parameters must be"):
            pol.rollouts(np.zeros((2, pol.num_params + 1)))


def test_bad_demo_rejected():
    with pytest.raises(ValueError, match="finite 1-D cycle"):
        RhythmicDMP(5).fit(np.array([0.0, np.nan, 1.0, 2.0]))
    with pytest.raises(ValueError, match="NaN"):
        DMPPolicy.from_trajectory([0.0, 1.0, np.inf])


def test_promp_policy_from_learnt_promp_reproduces_its_mean():
    from hexo_motion.core.promp import ProMP
    z = phase_grid(80)
    demos = [np.stack([np.sin(2 * np.pi * z) * a, np.cos(2 * np.pi * z) * a], axis=1) for a in (0.9, 1.0, 1.1)]
    promp = ProMP.fit(demos, ["hip", "knee"], num_basis=8)
    pol = ProMPPolicy.from_promp(promp, 80)
    np.testing.assert_allclose(pol.trajectory(promp.mean_w).T, promp.mean_trajectory(z), atol=1e-12)
