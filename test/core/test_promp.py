"""Multi-joint ProMP against independent references: known weights, np.cov, information-form Bayes,
closed-form Gaussian densities with np.linalg.inv / slogdet, Monte-Carlo sampling and finite
differences."""
import numpy as np
import pytest

from hexo_motion.core.basis import VonMisesBasis
from hexo_motion.core.promp import ProMP, default_width, diagonal_shrinkage_intensity, fit_weights

JOINTS = ("hip", "knee", "ankle")


def _demos_from_weights(weights, basis, lengths):
    """Noise-free cycles of different sample counts generated from known per-demo weights."""
    J = weights.shape[1] // basis.num_basis
    out = []
    for w, T in zip(weights, lengths):
        z = np.arange(T) / T
        out.append(basis.values(z) @ w.reshape(J, basis.num_basis).T)
    return out


@pytest.fixture(scope="module")
def model():
    """A 2-joint model from 6 noisy random demonstrations (rank-deficient sample covariance)."""
    rng = np.random.default_rng(7)
    basis = VonMisesBasis(8, default_width(8))
    true = rng.normal([0.3] * 8 + [0.6] * 8, 0.1, size=(6, 16))
    demos = [d + rng.normal(0, 0.01, d.shape) for d in _demos_from_weights(true, basis, [90, 110, 100, 95, 120, 105])]
    return ProMP.fit(demos, ["hip", "knee"], num_basis=8)


def test_fit_weights_recovers_known_weights():
    rng = np.random.default_rng(0)
    basis = VonMisesBasis(10, 0.25)
    w_true = rng.normal(0.0, 0.5, size=(3, 10))
    z = np.arange(173) / 173
    y = basis.values(z) @ w_true.T                              # (T, 3)
    w = fit_weights(z, y, basis, ridge=1e-9)
    np.testing.assert_allclose(w, w_true.reshape(-1), atol=1e-5)
    np.testing.assert_allclose(fit_weights(z, y[:, 1], basis, ridge=1e-9), w_true[1], atol=1e-5)


def test_fit_weights_equals_augmented_least_squares():
    """Eq. 8 with lambda = 0.01 is least squares on [Phi; sqrt(lambda) I] w = [y; 0] (a different solver)."""
    rng = np.random.default_rng(1)
    basis = VonMisesBasis(10, 0.25)
    z = np.sort(rng.uniform(0, 1, 37))
    y = rng.normal(size=(37, 2))
    phi = basis.values(z)
    aug = np.vstack([phi, np.sqrt(0.01) * np.eye(10)])
    ref = np.linalg.lstsq(aug, np.vstack([y, np.zeros((10, 2))]), rcond=None)[0]
    np.testing.assert_allclose(fit_weights(z, y, basis, 0.01), ref.T.reshape(-1), atol=1e-10)


def test_fit_mean_and_covariance_are_eq9_plus_floor():
    rng = np.random.default_rng(2)
    basis = VonMisesBasis(5, 1.0)
    true = rng.normal(size=(40, 15))                            # M = 40 > J*N = 15: full rank
    demos = _demos_from_weights(true, basis, rng.integers(60, 140, size=40))
    m = ProMP.fit(demos, JOINTS, num_basis=5, width=1.0, ridge=1e-10, cov_shrinkage=0.0, min_variance=1e-6)
    np.testing.assert_allclose(m.mean_w, true.mean(axis=0), atol=1e-5)
    np.testing.assert_allclose(m.cov_w, np.cov(true, rowvar=False) + 1e-6 * np.eye(15), atol=1e-5)
    assert m.num_demos == 40 and m.num_weights == 15 and m.joint_names == JOINTS
    # shrinkage: off-diagonals scaled by (1 - s), diagonal kept
    s = ProMP.fit(demos, JOINTS, num_basis=5, width=1.0, ridge=1e-10, cov_shrinkage=0.3)
    off = ~np.eye(15, dtype=bool)
    np.testing.assert_allclose(s.cov_w[off], 0.7 * m.cov_w[off], atol=1e-12)
    np.testing.assert_allclose(np.diag(s.cov_w), np.diag(m.cov_w), atol=1e-12)
    assert s.metadata["cov_shrinkage"] == 0.3


def test_auto_shrinkage_matches_schaefer_strimmer_by_loops():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(7, 4)) @ rng.normal(size=(4, 4))
    M, d = x.shape
    xc = x - x.mean(axis=0)
    num = den = 0.0
    for i in range(d):
        for j in range(d):
            if i == j:
                continue
            w = xc[:, i] * xc[:, j]
            num += M / (M - 1) ** 3 * np.sum((w - w.mean()) ** 2)
            den += (M / (M - 1) * w.mean()) ** 2
    assert diagonal_shrinkage_intensity(x) == pytest.approx(min(1.0, num / den), rel=1e-12)
    assert diagonal_shrinkage_intensity(x[:2]) == 1.0


def test_few_demos_give_positive_definite_covariance(model):
    assert model.num_demos == 6 < model.num_weights
    assert 0.0 < model.metadata["cov_shrinkage"] <= 1.0
    assert np.linalg.eigvalsh(model.cov_w).min() > 0.0
    np.testing.assert_allclose(model.cov_cholesky @ model.cov_cholesky.T, model.cov_w, atol=1e-14)
    one = ProMP.fit([np.ones((50, 2))], ["a", "b"], num_basis=4, width=0.5, min_variance=1e-6)
    np.testing.assert_allclose(one.cov_w, 1e-6 * np.eye(8), atol=1e-15)


def test_observation_noise_is_the_residual_variance():
    rng = np.random.default_rng(4)
    basis = VonMisesBasis(6, 0.7)
    true = rng.normal(size=(20, 12))
    sigma = np.array([0.02, 0.05])
    demos = [d + rng.normal(0, sigma, d.shape) for d in _demos_from_weights(true, basis, [400] * 20)]
    m = ProMP.fit(demos, ["a", "b"], num_basis=6, width=0.7, ridge=1e-8)
    np.testing.assert_allclose(np.sqrt(m.obs_noise), sigma, rtol=0.03)


def test_block_design_and_trajectories_agree(model):
    z = np.linspace(0, 1, 23, endpoint=False)
    psi, dpsi = model.block_design(z)
    phi, dphi = model.design(z)
    assert psi.shape == (23 * 2, 16) and phi.shape == (23, 8)
    np.testing.assert_allclose((psi @ model.mean_w).reshape(23, 2), model.mean_trajectory(z), atol=1e-14)
    np.testing.assert_allclose((dpsi @ model.mean_w).reshape(23, 2) * 1.3, model.velocity(z, 1.3), atol=1e-13)
    np.testing.assert_allclose(model.mean_trajectory(z)[:, 1], phi @ model.mean_w[8:], atol=1e-14)
    batch = model.sample(4, rng=0)
    np.testing.assert_allclose(model.mean_trajectory(z, batch)[2], model.mean_trajectory(z, batch[2]), atol=1e-14)


def test_velocity_matches_finite_differences_of_mean_trajectory(model):
    z = np.linspace(0, 1, 40, endpoint=False)
    dz = 1e-6
    rate = 0.9                                                   # 1 / stride time
    fd = (model.mean_trajectory(z + dz) - model.mean_trajectory(z - dz)) / (2 * dz) * rate
    np.testing.assert_allclose(model.velocity(z, rate), fd, atol=1e-6)
    rates = np.linspace(0.5, 1.5, 40)
    np.testing.assert_allclose(model.velocity(z, rates), fd / rate * rates[:, None], atol=1e-6)


def test_eq7_variance_matches_monte_carlo(model):
    z = np.linspace(0, 1, 15, endpoint=False)
    rng = np.random.default_rng(5)
    w = rng.multivariate_normal(model.mean_w, model.cov_w, size=100_000)   # numpy's SVD sampler
    q = model.mean_trajectory(z, w) + rng.normal(0.0, np.sqrt(model.obs_noise), (100_000, 15, 2))
    qd = model.velocity(z, 1.2, w)
    dist = model.distribution(z, phase_rate=1.2)
    np.testing.assert_allclose(dist.position_mean, q.mean(axis=0), atol=3e-3)
    np.testing.assert_allclose(dist.position_var, q.var(axis=0), rtol=0.02)
    np.testing.assert_allclose(dist.velocity_mean, qd.mean(axis=0), atol=0.03)
    np.testing.assert_allclose(dist.velocity_var, qd.var(axis=0), rtol=0.02)
    np.testing.assert_allclose(dist.position_std ** 2, dist.position_var)


def test_sample_has_the_model_mean_and_covariance(model):
    w = model.sample(100_000, rng=np.random.default_rng(6))
    assert w.shape == (100_000, 16)
    np.testing.assert_allclose(w.mean(axis=0), model.mean_w, atol=4 * np.sqrt(np.diag(model.cov_w).max() / 1e5))
    np.testing.assert_allclose(np.cov(w, rowvar=False), model.cov_w, atol=0.03 * np.abs(model.cov_w).max())
    np.testing.assert_array_equal(model.sample(3, rng=11), model.sample(3, rng=11))


def test_mahalanobis_and_log_likelihood_closed_form(model):
    w = model.sample(5, rng=1)
    d = w - model.mean_w
    inv = np.linalg.inv(model.cov_w)
    _, logdet = np.linalg.slogdet(model.cov_w)
    m2 = np.einsum("ki,ij,kj->k", d, inv, d)
    np.testing.assert_allclose(model.mahalanobis(w), np.sqrt(m2), rtol=1e-8)
    assert isinstance(model.mahalanobis(w[0]), float)
    assert model.mahalanobis(model.mean_w) == 0.0
    ref_ll = -0.5 * (16 * np.log(2 * np.pi) + logdet + m2)
    np.testing.assert_allclose(model.log_likelihood(w), ref_ll, rtol=1e-9)
    assert model.log_likelihood(w[3]) == pytest.approx(ref_ll[3], rel=1e-9)


def test_trajectory_log_likelihood_closed_form(model):
    z = np.array([0.05, 0.4, 0.77])
    q = model.mean_trajectory(z) + 0.05
    # hand-built marginal: vec(q) ~ N(A mu, A S A^T + Sigma_y), A rows = joint blocks of Phi(z_t)
    phi = VonMisesBasis(8, model.width).values(z)
    A = np.zeros((6, 16))
    for t in range(3):
        A[2 * t, :8] = phi[t]
        A[2 * t + 1, 8:] = phi[t]
    cov = A @ model.cov_w @ A.T + np.diag(np.tile(model.obs_noise, 3))
    r = q.reshape(-1) - A @ model.mean_w
    ref = -0.5 * (6 * np.log(2 * np.pi) + np.linalg.slogdet(cov)[1] + r @ np.linalg.inv(cov) @ r)
    assert model.trajectory_log_likelihood(z, q) == pytest.approx(ref, rel=1e-9)
    # one point, one joint: the univariate Eq. 7 marginal
    dist = model.distribution([0.4])
    one = ProMP(["hip"], 8, model.width, mean_w=model.mean_w[:8], cov_w=model.cov_w[:8, :8],
                obs_noise=model.obs_noise[:1])
    x = 0.31
    uni = -0.5 * (np.log(2 * np.pi * dist.position_var[0, 0]) + (x - dist.position_mean[0, 0]) ** 2 / dist.position_var[0, 0])
    assert one.trajectory_log_likelihood([0.4], [x]) == pytest.approx(uni, rel=1e-10)


def test_conditioning_matches_brute_force_joint_gaussian(model):
    """Condition the joint Gaussian of [w; y], y = H w + noise, by the Schur complement of its
    full covariance inverted with np.linalg.inv (the implementation uses the information form)."""
    z_obs = np.array([0.1, 0.35, 0.6])
    q_obs = np.array([[0.35, 0.5], [0.2, 0.7], [0.4, 0.8]])
    noise = 1e-4
    post = model.condition(z_obs, q_obs, obs_noise=noise)
    phi = VonMisesBasis(8, model.width).values(z_obs)
    H = np.zeros((6, 16))
    for t in range(3):
        H[2 * t, :8] = phi[t]
        H[2 * t + 1, 8:] = phi[t]
    S, mu = model.cov_w, model.mean_w
    joint_cov = np.block([[S, S @ H.T], [H @ S, H @ S @ H.T + noise * np.eye(6)]])
    s_wy, s_yy_inv = joint_cov[:16, 16:], np.linalg.inv(joint_cov[16:, 16:])
    mean_ref = mu + s_wy @ s_yy_inv @ (q_obs.reshape(-1) - H @ mu)
    cov_ref = S - s_wy @ s_yy_inv @ s_wy.T
    np.testing.assert_allclose(post.mean_w, mean_ref, atol=1e-7)
    np.testing.assert_allclose(post.cov_w, cov_ref, atol=1e-9)
    assert np.linalg.eigvalsh(post.cov_w).min() > 0
    assert post.joint_names == model.joint_names and post.num_demos == model.num_demos


def test_conditioning_on_one_joint_moves_the_correlated_other():
    # two joints whose weights are perfectly shifted together in the demonstrations
    offsets = np.linspace(-0.2, 0.2, 12)
    z = np.arange(100) / 100
    demos = [np.column_stack([0.3 + o + 0.2 * np.sin(2 * np.pi * z), 0.6 + o + 0.3 * np.cos(2 * np.pi * z)]) for o in offsets]
    m = ProMP.fit(demos, ["hip", "knee"], num_basis=6, cov_shrinkage=0.0)
    post = m.condition([0.25], [0.3 + 0.15 + 0.2], obs_noise=1e-6, joints=["hip"])
    assert post.mean_trajectory([0.25])[0, 0] == pytest.approx(0.65, abs=2e-3)
    # the knee follows the hip's +0.15 offset through the learned correlation
    np.testing.assert_allclose(post.mean_trajectory(z)[:, 1] - m.mean_trajectory(z)[:, 1], 0.15, atol=0.01)
    # a default (fitted) noise also works and shrinks the variance at the observed phase
    post2 = m.condition([0.25], [0.65], joints="hip")
    assert post2.distribution([0.25]).position_var[0, 0] < m.distribution([0.25]).position_var[0, 0]


def test_with_mean_keeps_covariance(model):
    w = model.sample(1, rng=3)[0]
    moved = model.with_mean(w)
    np.testing.assert_array_equal(moved.mean_w, w)
    np.testing.assert_array_equal(moved.cov_w, model.cov_w)
    assert moved.mahalanobis(model.mean_w) == pytest.approx(model.mahalanobis(w), rel=1e-12)
    with pytest.raises(ValueError, match="16"):
        model.with_mean(w[:10])


def test_bad_inputs_are_rejected_with_clear_messages(model):
    ok = np.zeros((50, 2))
    with pytest.raises(ValueError, match=r"demonstration 1 has shape \(50, 3\)"):
        ProMP.fit([ok, np.zeros((50, 3))], ["hip", "knee"])
    with pytest.raises(ValueError, match="demonstration 0: .*NaN"):
        ProMP.fit([np.full((50, 2), np.nan)], ["hip", "knee"])
    with pytest.raises(ValueError, match="2 phase arrays for 1"):
        ProMP.fit([ok], ["hip", "knee"], phases=[np.zeros(50), np.zeros(50)])
    with pytest.raises(ValueError, match="50 samples but 49 phases"):
        ProMP.fit([ok], ["hip", "knee"], phases=[np.zeros(49)])
    with pytest.raises(ValueError, match="at least one"):
        ProMP.fit([], ["hip"])
    with pytest.raises(ValueError, match="cov_shrinkage"):
        ProMP.fit([ok], ["hip", "knee"], cov_shrinkage=1.5)
    with pytest.raises(ValueError, match="unique"):
        ProMP(["hip", "hip"])
    with pytest.raises(ValueError, match="unknown joint 'ankle'"):
        model.condition([0.1], [0.2], joints=["ankle"])
    with pytest.raises(ValueError, match="weights must have shape"):
        model.mahalanobis(np.zeros(15))
    with pytest.raises(ValueError, match="not positive definite"):
        ProMP(["a"], 2, 0.5, cov_w=np.array([[1.0, 2.0], [2.0, 1.0]]))
    with pytest.raises(ValueError, match="mean has 3 entries, expected 4 = 2 joints x 2 basis"):
        ProMP(["a", "b"], 2, 0.5, mean_w=np.zeros(3))
