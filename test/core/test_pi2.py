"""PI^2: cost-to-go probabilities, the update against an explicit loop implementation, and a DMP
improving on the paper's Eq. 17 -> 18 task."""
import numpy as np
import pytest

from hexo_motion.core.pi2 import PI2, PI2Config, pi2_update, step_probabilities
from hexo_motion.core.pibb import eliteness_probabilities
from hexo_motion.core.policies import DMPPolicy, TrackingTask, phase_grid, run_adaptation


def test_step_probabilities_use_cost_to_go():
    rng = np.random.default_rng(0)
    c = rng.exponential(size=(6, 9))
    p = step_probabilities(c, h=10.0)
    for t in range(9):
        np.testing.assert_allclose(p[:, t], eliteness_probabilities(c[:, t:].sum(axis=1), 10.0))
    np.testing.assert_allclose(step_probabilities(np.ones((4, 3))), 0.25)   # flat -> uniform


def _explicit_pi2(theta, eps, costs, g, h, r):
    """Theodorou et al. 2010 Table 1, loops over t and k, M_t materialised, one joint."""
    k, e = costs.shape
    n = g.shape[1]
    r_inv = np.linalg.inv(r)
    num = np.zeros(n)
    den = np.zeros(n)
    for t in range(e):
        s = costs[:, t:].sum(axis=1)
        p = np.exp(-h * (s - s.min()) / (s.max() - s.min()))
        p /= p.sum()
        gt = g[t][:, None]
        m = r_inv @ gt @ gt.T / (gt.T @ r_inv @ gt).item()
        d_t = sum(p[i] * (m @ eps[i]) for i in range(k))
        w = (e - t) * g[t]
        num += w * d_t
        den += w
    return theta + num / den


def test_pi2_update_matches_explicit_loops():
    rng = np.random.default_rng(1)
    k, e, n = 7, 11, 4
    g = rng.uniform(0.05, 1.0, (e, n))
    g /= g.sum(axis=1, keepdims=True)
    theta, eps, costs = rng.standard_normal(n), rng.standard_normal((k, n)), rng.exponential(size=(k, e))
    a = rng.standard_normal((n, n))
    r = a @ a.T + n * np.eye(n)
    new, delta, p = pi2_update(theta, eps, costs, g, PI2Config(num_rollouts=k), control_matrix=r)
    np.testing.assert_allclose(new, _explicit_pi2(theta, eps, costs, g, 10.0, r), rtol=1e-10)
    np.testing.assert_allclose(new - theta, delta)
    assert p.shape == (k, e)


def test_pi2_multi_joint_is_per_joint_update_with_shared_cost():
    rng = np.random.default_rng(2)
    k, e, n = 5, 8, 3
    g = rng.uniform(0.1, 1.0, (e, n))
    theta, eps, costs = rng.standard_normal(2 * n), rng.standard_normal((k, 2 * n)), rng.exponential(size=(k, e))
    new, _, _ = pi2_update(theta, eps, costs, g, PI2Config(num_rollouts=k))
    for j in range(2):
        sl = slice(j * n, (j + 1) * n)
        np.testing.assert_allclose(new[sl], _explicit_pi2(theta[sl], eps[:, sl], costs, g, 10.0, np.eye(n)))


def _eq(t, a1, a2):
    return -a1 * np.cos(2 * np.pi * t) + np.sin(2 * np.pi * t) + a2 * np.cos(4 * np.pi * t) + np.sin(4 * np.pi * t)


def test_pi2_improves_dmp_on_paper_task():
    """DMP N = 20, K = 50, sigma = 65 (trajectory-space exploration matched to the ProMP bench),
    decay 0.9. Start R = 0.455; seeds 0-4 measured R_10 = 0.020-0.032 -> bound 0.07."""
    z = phase_grid(150)
    pol = DMPPolicy.from_trajectory(_eq(z, 1.0, 1.0), num_basis=20)
    task = TrackingTask(_eq(z, 0.5, 0.5))
    opt = PI2(pol.initial_parameters, 65.0 ** 2 * np.ones(20), pol.basis_values,
              PI2Config(50, exploration="decay", decay=0.9), rng=0)
    r = run_adaptation(pol, task, opt, 10)
    assert r[0] == pytest.approx(0.455, abs=2e-3)
    assert r[10] < 0.07
    np.testing.assert_allclose(opt.covariance, 0.9 ** 20 * 65.0 ** 2 * np.eye(20))


def test_pi2_errors():
    opt = PI2(np.zeros(4), np.eye(4), np.ones((5, 4)) / 4, PI2Config(num_rollouts=3), rng=0)
    with pytest.raises(RuntimeError, match="without a preceding ask"):
        opt.tell(np.ones((3, 5)))
    opt.ask()
    with pytest.raises(ValueError, match="do not match"):
        opt.tell(np.ones((3, 6)))
    with pytest.raises(ValueError, match="'fixed' or 'decay'"):
        PI2Config(exploration="adapt")
