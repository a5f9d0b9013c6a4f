"""Multi-joint rhythmic Probabilistic Movement Primitive (paper Sec. 2.1-2.2, Eq. 1-9).

One gait cycle of J joints is q_j(z) = Phi(z)^T w_j, z in [0, 1) the gait phase (heel strike to
heel strike), Phi the N normalised von Mises bumps of :mod:`hexo_motion.core.basis`. The weights of
all joints are stacked joint by joint into one vector

    w = [w_hip(0..N-1), w_knee(0..N-1), ...]      (J*N,)

and modelled as ONE Gaussian w ~ N(mean_w, cov_w) with a FULL (J*N x J*N) covariance, so the
correlations between joints (a wearer who flexes the hip more also flexes the knee more) are kept.

Learning (Eq. 8-9): every demonstration cycle gets its own ridge-regression weights, their sample
mean and covariance are the MLE parameters, with the covariance made positive definite
(:meth:`ProMP.fit`)::

    cov_w = (1 - s) * S + s * diag(S) + min_variance * I

``s = cov_shrinkage`` in [0, 1] or "auto" (default: the Schaefer-Strimmer intensity, see
:func:`diagonal_shrinkage_intensity`), ``min_variance`` in rad^2 (default 1e-6). A Cholesky
factorisation is the positive-definiteness check; it is computed once per model and cached, so
Mahalanobis distances, log-likelihoods and sampling are triangular products. Sigma_y (Eq. 7) is a
diagonal of per-joint POSITION variances (rad^2): the pooled squared residuals of the
demonstrations' own ridge fits over their degrees of freedom (sum_m T_m - M*N, at least 1),
floored at ``min_variance``; velocities get no observation noise term.
Why: docs/decisions.md, "ProMP covariance: shrinkage toward the diagonal, a variance floor".

Width default: h = 25 / N^2 (0.25 for N = 10), see :func:`default_width`.

All angles are radians; velocities are dq/dz * dz/dt, so they take a phase rate (1 / stride time in
1/s for a uniformly advancing phase).
"""
from __future__ import annotations

import dataclasses
from typing import Mapping, Sequence

import numpy as np

from .basis import VonMisesBasis

def default_width(num_basis: int) -> float:
    """Von Mises width h = 25 / N^2 (paper convention exp(cos(2 pi (z - c)) / h)) for N basis.

    Raises ValueError unless `num_basis` is a positive integer.
    Why: docs/decisions.md, "ProMP basis width: h = 25/N^2".
    """
    return 25.0 / _check_num_basis(num_basis) ** 2


def _check_num_basis(num_basis) -> int:
    if isinstance(num_basis, bool) or int(num_basis) != num_basis or num_basis < 1:
        raise ValueError(f"num_basis must be a positive integer, got {num_basis!r}")
    return int(num_basis)


DEFAULT_NUM_BASIS = 10
DEFAULT_WIDTH = default_width(DEFAULT_NUM_BASIS)  # 0.25
DEFAULT_RIDGE = 1e-2
DEFAULT_COV_SHRINKAGE = "auto"
DEFAULT_MIN_VARIANCE = 1e-6  # rad^2


def _as_phase(z) -> np.ndarray:
    z = np.atleast_1d(np.asarray(z, dtype=float))
    if z.ndim != 1:
        raise ValueError(f"phase must be a scalar or a 1-D array, got shape {z.shape}")
    if not np.all(np.isfinite(z)):
        raise ValueError("phase contains NaN or infinite values")
    return z


def fit_weights(phase: np.ndarray, values: np.ndarray, basis: VonMisesBasis,
                ridge: float = DEFAULT_RIDGE) -> np.ndarray:
    """Ridge-regression weights of one demonstration (Eq. 8): (Phi^T Phi + ridge I)^-1 Phi^T Y.

    ``phase`` (T,), ``values`` (T,) for one joint or (T, J). Returns (N,) or (J*N,) stacked joint by
    joint (all joints share Phi, so one N x N solve serves every joint).
    """
    z = _as_phase(phase)
    y = np.asarray(values, dtype=float)
    single = y.ndim == 1
    y2 = y[:, None] if single else y
    if y2.ndim != 2 or y2.shape[0] != z.shape[0]:
        raise ValueError(f"values must have shape ({z.shape[0]},) or ({z.shape[0]}, J) to match "
                         f"the phase, got {y.shape}")
    if not np.all(np.isfinite(y2)):
        raise ValueError("demonstration values contain NaN or infinite values")
    if not np.isfinite(ridge) or ridge < 0.0:
        raise ValueError(f"ridge must be a finite non-negative number, got {ridge!r}")
    phi = basis.values(z)                                        # (T, N)
    gram = phi.T @ phi + ridge * np.eye(basis.num_basis)
    w = np.linalg.solve(gram, phi.T @ y2)                        # (N, J)
    return w[:, 0] if single else w.T.reshape(-1)


def diagonal_shrinkage_intensity(samples: np.ndarray) -> float:
    """Optimal shrinkage of a sample covariance toward its diagonal, Schaefer & Strimmer (2005)
    target D: sum_{i!=j} Var(S_ij) / sum_{i!=j} S_ij^2 in [0, 1]; samples (M, d). 1 when M < 3 or
    there are no off-diagonal correlations to estimate."""
    x = np.asarray(samples, dtype=float)
    M, d = x.shape
    if M < 3 or d < 2:
        return 1.0
    x = x - x.mean(axis=0)
    prods = x[:, :, None] * x[:, None, :]                      # (M, d, d) per-sample products
    mean_prod = prods.mean(axis=0)
    s = mean_prod * (M / (M - 1))
    var_s = np.sum((prods - mean_prod) ** 2, axis=0) * (M / (M - 1) ** 3)
    off = ~np.eye(d, dtype=bool)
    denom = np.sum(s[off] ** 2)
    if denom <= 0.0:
        return 1.0
    return float(np.clip(np.sum(var_s[off]) / denom, 0.0, 1.0))


@dataclasses.dataclass(frozen=True)
class TrajectoryDistribution:
    """Eq. 7 marginals at T phases: means and variances per joint, each (T, J), radians (/s)."""

    position_mean: np.ndarray
    position_var: np.ndarray
    velocity_mean: np.ndarray
    velocity_var: np.ndarray

    @property
    def position_std(self) -> np.ndarray:
        return np.sqrt(self.position_var)


class ProMP:
    """Gaussian over stacked per-joint weights; see the module docstring for the decisions.

    Construct with :meth:`fit` from demonstrations, or directly from parameters (a loaded model).
    Without ``mean_w``/``cov_w`` the model is a zero-mean unit-covariance prior. Instances are
    treated as immutable: methods that change the model return a new one.
    """

    def __init__(self, joint_names: Sequence[str], num_basis: int = DEFAULT_NUM_BASIS,
                 width: float | None = None, ridge: float = DEFAULT_RIDGE,
                 mean_w=None, cov_w=None, obs_noise=None, num_demos: int = 0,
                 metadata: Mapping | None = None, _chol: np.ndarray | None = None,
                 _chol_inv: np.ndarray | None = None):
        names = tuple(str(n) for n in joint_names)
        if not names:
            raise ValueError("a ProMP needs at least one joint name")
        if len(set(names)) != len(names):
            raise ValueError(f"joint names must be unique, got {list(names)}")
        self.joint_names = names
        num_basis = _check_num_basis(num_basis)
        width = default_width(num_basis) if width is None else width
        self.basis = VonMisesBasis(num_basis, float(width))
        if not np.isfinite(ridge) or ridge < 0.0:
            raise ValueError(f"ridge must be a finite non-negative number, got {ridge!r}")
        self.ridge = float(ridge)
        dim = self.num_joints * self.num_basis
        shape_note = f"{self.num_joints} joints x {self.num_basis} basis"
        mean = np.zeros(dim) if mean_w is None else np.array(mean_w, dtype=float).reshape(-1)
        if mean.shape != (dim,):
            raise ValueError(f"mean has {mean.size} entries, expected {dim} = {shape_note}")
        cov = np.eye(dim) if cov_w is None else np.array(cov_w, dtype=float)
        if cov.shape != (dim, dim):
            raise ValueError(f"covariance has shape {cov.shape}, expected ({dim}, {dim}) = {shape_note}")
        noise = (np.full(self.num_joints, DEFAULT_MIN_VARIANCE) if obs_noise is None
                 else np.array(obs_noise, dtype=float).reshape(-1))
        if noise.shape != (self.num_joints,):
            raise ValueError(f"observation noise has {noise.size} entries, expected one variance "
                             f"per joint ({self.num_joints})")
        for label, arr in (("mean", mean), ("covariance", cov), ("observation noise", noise)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{label} contains NaN or infinite values")
        if np.any(noise <= 0.0):
            raise ValueError("observation noise variances must be positive")
        if not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-12):
            raise ValueError("covariance is not symmetric")
        cov = 0.5 * (cov + cov.T)
        if _chol is None:
            try:
                _chol = np.linalg.cholesky(cov)
            except np.linalg.LinAlgError:
                raise ValueError("covariance is not positive definite") from None
        self.mean_w = mean
        self.cov_w = cov
        self.obs_noise = noise
        self.num_demos = int(num_demos)
        self.metadata = dict(metadata or {})
        self._chol = _chol
        # Inverse Cholesky factor, once: Mahalanobis distances become one triangular matvec.
        self._chol_inv = np.linalg.inv(_chol) if _chol_inv is None else _chol_inv
        self._log_det = 2.0 * float(np.sum(np.log(np.diag(_chol))))
        for arr in (self.mean_w, self.cov_w, self.obs_noise, self._chol, self._chol_inv):
            arr.setflags(write=False)

    # ------------------------------------------------------------------ sizes and properties
    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    @property
    def num_basis(self) -> int:
        return self.basis.num_basis

    @property
    def width(self) -> float:
        return self.basis.width

    @property
    def num_weights(self) -> int:
        return self.num_joints * self.num_basis

    @property
    def cov_cholesky(self) -> np.ndarray:
        """Lower Cholesky factor L of cov_w (L L^T = cov_w), cached."""
        return self._chol

    def joint_index(self, joint) -> int:
        """Index of a joint given its name or index."""
        if isinstance(joint, (int, np.integer)):
            if not 0 <= joint < self.num_joints:
                raise ValueError(f"joint index {joint} out of range for {self.num_joints} joints")
            return int(joint)
        try:
            return self.joint_names.index(str(joint))
        except ValueError:
            raise ValueError(f"unknown joint {joint!r}; this model has {list(self.joint_names)}") from None

    def __repr__(self) -> str:
        return (f"ProMP(joints={list(self.joint_names)}, num_basis={self.num_basis}, "
                f"width={self.width}, num_demos={self.num_demos})")

    # ------------------------------------------------------------------ learning (Eq. 8-9)
    @classmethod
    def fit(cls, demos: Sequence[np.ndarray], joint_names: Sequence[str], phases=None,
            num_basis: int = DEFAULT_NUM_BASIS, width: float | None = None,
            ridge: float = DEFAULT_RIDGE, cov_shrinkage: float | str = DEFAULT_COV_SHRINKAGE,
            min_variance: float = DEFAULT_MIN_VARIANCE, metadata: Mapping | None = None) -> "ProMP":
        """Learn from M demonstration cycles, each (T_m, J) positions in radians (T_m may differ).

        ``phases``: one (T_m,) array per demo; default the uniform z = arange(T_m) / T_m (first
        sample = heel strike, the closing heel strike not included; see :mod:`.cycles`).
        ``cov_shrinkage`` in [0, 1] or "auto" and ``min_variance`` > 0 regularise the covariance
        (module doc); the intensity used is stored in ``metadata["cov_shrinkage"]``.
        """
        names = tuple(joint_names)
        demos = list(demos)
        if not demos:
            raise ValueError("ProMP.fit needs at least one demonstration")
        if phases is not None:
            phases = list(phases)
            if len(phases) != len(demos):
                raise ValueError(f"got {len(phases)} phase arrays for {len(demos)} demonstrations")
        if not (cov_shrinkage == "auto" or (isinstance(cov_shrinkage, (int, float))
                                            and 0.0 <= cov_shrinkage <= 1.0)):
            raise ValueError(f"cov_shrinkage must be 'auto' or a number in [0, 1], got {cov_shrinkage!r}")
        if not np.isfinite(min_variance) or min_variance <= 0.0:
            raise ValueError(f"min_variance must be a positive number, got {min_variance!r}")
        num_basis = _check_num_basis(num_basis)
        width = default_width(num_basis) if width is None else width
        basis = VonMisesBasis(num_basis, float(width))
        J, N = len(names), basis.num_basis
        weights = np.empty((len(demos), J * N))
        sq_residual = np.zeros(J)
        num_samples = 0
        for m, demo in enumerate(demos):
            y = np.asarray(demo, dtype=float)
            if y.ndim == 1 and J == 1:
                y = y[:, None]
            if y.ndim != 2 or y.shape[1] != J or y.shape[0] < 1:
                raise ValueError(f"demonstration {m} has shape {y.shape}, expected (T, {J}) for "
                                 f"joints {list(names)}")
            z = (np.arange(y.shape[0]) / y.shape[0]) if phases is None else _as_phase(phases[m])
            if z.shape[0] != y.shape[0]:
                raise ValueError(f"demonstration {m} has {y.shape[0]} samples but {z.shape[0]} phases")
            try:
                weights[m] = fit_weights(z, y, basis, ridge)
            except ValueError as exc:
                raise ValueError(f"demonstration {m}: {exc}") from None
            residual = y - basis.values(z) @ weights[m].reshape(J, N).T
            sq_residual += np.sum(residual ** 2, axis=0)
            num_samples += y.shape[0]
        M = len(demos)
        mean = weights.mean(axis=0)
        centred = weights - mean
        sample_cov = centred.T @ centred / (M - 1) if M > 1 else np.zeros((J * N, J * N))
        if cov_shrinkage == "auto":
            cov_shrinkage = diagonal_shrinkage_intensity(weights)
        assert not isinstance(cov_shrinkage, str)  # "auto" replaced; any other string refused above
        cov = (1.0 - cov_shrinkage) * sample_cov
        cov[np.diag_indices_from(cov)] = np.diag(sample_cov) + min_variance
        obs_noise = np.maximum(sq_residual / max(num_samples - M * N, 1), min_variance)
        meta = {"cov_shrinkage": float(cov_shrinkage), "min_variance": float(min_variance)}
        meta.update(metadata or {})
        return cls(names, N, basis.width, ridge, mean, cov, obs_noise, M, meta)

    # ------------------------------------------------------------------ design matrices
    def design(self, z) -> tuple[np.ndarray, np.ndarray]:
        """Per-joint basis matrices (Phi, dPhi/dz), each (T, N); q_j(z) = Phi @ w_j."""
        return self.basis.values_and_derivatives(_as_phase(z))

    def block_design(self, z) -> tuple[np.ndarray, np.ndarray]:
        """(Psi, dPsi/dz), each (T*J, J*N), for the stacked weight vector.

        Row t*J + j is joint j at phase z[t], so ``(Psi @ w).reshape(T, J)`` is the trajectory.
        """
        phi, dphi = self.design(z)
        eye = np.eye(self.num_joints)
        T = phi.shape[0]
        psi = np.einsum("jk,tn->tjkn", eye, phi).reshape(T * self.num_joints, self.num_weights)
        dpsi = np.einsum("jk,tn->tjkn", eye, dphi).reshape(T * self.num_joints, self.num_weights)
        return psi, dpsi

    def _weights(self, weights) -> np.ndarray:
        w = self.mean_w if weights is None else np.asarray(weights, dtype=float)
        if w.shape[-1] != self.num_weights or w.ndim > 2:
            raise ValueError(f"weights must have shape ({self.num_weights},) or (n, {self.num_weights})"
                             f" = {self.num_joints} joints x {self.num_basis} basis, got {w.shape}")
        return w

    def _per_joint(self, w: np.ndarray) -> np.ndarray:
        """Stacked weights (..., J*N) as (..., N, J) columns, so Phi (T, N) @ it is (..., T, J)."""
        return w.reshape(w.shape[:-1] + (self.num_joints, self.num_basis)).swapaxes(-1, -2)

    # ------------------------------------------------------------------ trajectories
    def mean_trajectory(self, z, weights=None) -> np.ndarray:
        """Positions (T, J) at phases z for ``weights`` (default mean_w); (n, T, J) for (n, J*N)."""
        w = self._weights(weights)
        phi = self.basis.values(_as_phase(z))
        return phi @ self._per_joint(w)

    def velocity(self, z, phase_rate=1.0, weights=None) -> np.ndarray:
        """Velocities dq/dt = dPhi/dz w * dz/dt, (T, J) (or (n, T, J)); phase_rate scalar or (T,)."""
        w = self._weights(weights)
        z = _as_phase(z)
        dphi = self.basis.derivatives(z)
        rate = np.asarray(phase_rate, dtype=float)
        if rate.ndim == 1:
            if rate.shape != z.shape:
                raise ValueError(f"phase_rate has shape {rate.shape}, expected a scalar or {z.shape}")
            rate = rate[:, None]
        return (dphi @ self._per_joint(w)) * rate

    def _joint_blocks(self) -> np.ndarray:
        """The J diagonal N x N blocks of cov_w, (J, N, N)."""
        J, N = self.num_joints, self.num_basis
        c4 = self.cov_w.reshape(J, N, J, N)
        return c4[np.arange(J), :, np.arange(J), :]

    def distribution(self, z, phase_rate=1.0) -> TrajectoryDistribution:
        """Eq. 7 per joint and phase: position mean Phi^T mu_j, variance Phi^T S_jj Phi + Sigma_y,j;
        velocity mean and variance the same with dPhi/dz * phase_rate and no observation noise."""
        z = _as_phase(z)
        phi, dphi = self.basis.values_and_derivatives(z)
        rate = np.asarray(phase_rate, dtype=float)
        rate = rate[:, None] if rate.ndim == 1 else rate
        blocks = self._joint_blocks()
        w = self.mean_w.reshape(self.num_joints, self.num_basis)
        pos_var = np.einsum("tn,jnm,tm->tj", phi, blocks, phi) + self.obs_noise
        vel_var = np.einsum("tn,jnm,tm->tj", dphi, blocks, dphi) * rate ** 2
        return TrajectoryDistribution(phi @ w.T, pos_var, (dphi @ w.T) * rate, vel_var)

    # ------------------------------------------------------------------ weight-space Gaussian
    def sample(self, n: int, rng=None) -> np.ndarray:
        """n weight vectors (n, J*N) from N(mean_w, cov_w); rng a numpy Generator or a seed."""
        rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        return self.mean_w + rng.standard_normal((int(n), self.num_weights)) @ self._chol.T

    def mahalanobis(self, weights):
        """sqrt((w - mu)^T cov_w^-1 (w - mu)); float for (J*N,), array (n,) for (n, J*N)."""
        w = self._weights(weights)
        d = (w - self.mean_w) @ self._chol_inv.T
        m = np.sqrt(np.sum(d * d, axis=-1))
        return float(m) if w.ndim == 1 else m

    def log_likelihood(self, weights):
        """log N(w | mean_w, cov_w); float for one vector, array for (n, J*N)."""
        m = np.asarray(self.mahalanobis(weights))
        ll = -0.5 * (self.num_weights * np.log(2.0 * np.pi) + self._log_det + m * m)
        return float(ll) if ll.ndim == 0 else ll

    def trajectory_log_likelihood(self, z, q) -> float:
        """log p(q | model) of a whole observed trajectory q (T, J) at phases z (T,), weights
        integrated out: N(vec q | Psi mu, Psi cov_w Psi^T + Sigma_y), Sigma_y independent per sample."""
        z = _as_phase(z)
        q = np.asarray(q, dtype=float)
        if q.ndim == 1 and self.num_joints == 1:
            q = q[:, None]
        if q.shape != (z.shape[0], self.num_joints):
            raise ValueError(f"q must have shape ({z.shape[0]}, {self.num_joints}), got {q.shape}")
        psi, _ = self.block_design(z)
        resid = q.reshape(-1) - psi @ self.mean_w
        noise = np.tile(self.obs_noise, z.shape[0])             # diagonal Sigma_y, (T*J,)
        # Woodbury / matrix-determinant lemma with cov = B B^T + diag(noise), B = Psi L: only a
        # (J*N x J*N) factorisation, whatever the number of samples T.
        b = psi @ self._chol
        g_chol = np.linalg.cholesky(np.eye(self.num_weights) + b.T @ (b / noise[:, None]))
        u = np.linalg.solve(g_chol, b.T @ (resid / noise))
        quad = float(resid @ (resid / noise) - u @ u)
        log_det = float(np.sum(np.log(noise)) + 2.0 * np.sum(np.log(np.diag(g_chol))))
        return -0.5 * (resid.size * np.log(2.0 * np.pi) + log_det + quad)

    # ------------------------------------------------------------------ new models from this one
    def _replace(self, mean_w=None, cov_w=None, chol=None, metadata=None) -> "ProMP":
        return ProMP(self.joint_names, self.num_basis, self.width, self.ridge,
                     self.mean_w if mean_w is None else mean_w,
                     self.cov_w if cov_w is None else cov_w,
                     self.obs_noise, self.num_demos,
                     self.metadata if metadata is None else metadata,
                     _chol=self._chol if cov_w is None else chol,
                     _chol_inv=self._chol_inv if cov_w is None else None)

    def with_mean(self, weights) -> "ProMP":
        """Same covariance (and cached factorisation), another mean (the adapter's update)."""
        w = np.asarray(weights, dtype=float)
        if w.shape != (self.num_weights,):
            raise ValueError(f"weights must have shape ({self.num_weights},) = {self.num_joints} "
                             f"joints x {self.num_basis} basis, got {w.shape}")
        return self._replace(mean_w=w)

    def condition(self, z_obs, q_obs, obs_noise=None, joints=None) -> "ProMP":
        """Gaussian conditioning of the weights on observed positions (Bayes / Kalman update).

        ``z_obs`` (K,) phases, ``q_obs`` (K, len(joints)) radians (or (K,) for one joint),
        ``joints`` names or indices observed (default all), ``obs_noise`` the observation VARIANCE
        in rad^2: a scalar, one per observed joint, or None for the model's fitted Sigma_y. Computed
        in information form (J*N-sized, however many points), so the result stays positive definite.
        """
        z = _as_phase(z_obs)
        idx = (list(range(self.num_joints)) if joints is None
               else [self.joint_index(j) for j in np.atleast_1d(np.asarray(joints, dtype=object))])
        q = np.asarray(q_obs, dtype=float)
        if q.ndim == 1 and len(idx) == 1:
            q = q[:, None]
        if q.shape != (z.shape[0], len(idx)):
            raise ValueError(f"q_obs must have shape ({z.shape[0]}, {len(idx)}) for joints "
                             f"{[self.joint_names[i] for i in idx]}, got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError("q_obs contains NaN or infinite values")
        noise = self.obs_noise[idx] if obs_noise is None else np.broadcast_to(
            np.asarray(obs_noise, dtype=float), (len(idx),))
        if np.any(~np.isfinite(noise)) or np.any(noise <= 0.0):
            raise ValueError("obs_noise must be positive finite variances")
        psi, _ = self.block_design(z)
        rows = (np.arange(z.shape[0])[:, None] * self.num_joints + np.asarray(idx)[None, :]).reshape(-1)
        h = psi[rows]                                             # (K*Jo, J*N)
        r = np.tile(noise, z.shape[0])
        # information form: posterior precision = cov_w^-1 + H^T R^-1 H, a (J*N x J*N) problem
        # however many points are observed; symmetric positive definite by construction.
        precision = self._chol_inv.T @ self._chol_inv + h.T @ (h / r[:, None])
        p_chol_inv = np.linalg.inv(np.linalg.cholesky(precision))
        cov = p_chol_inv.T @ p_chol_inv
        cov = 0.5 * (cov + cov.T)
        mean = self.mean_w + cov @ (h.T @ ((q.reshape(-1) - h @ self.mean_w) / r))
        meta = dict(self.metadata, conditioned_on=int(q.size))
        return ProMP(self.joint_names, self.num_basis, self.width, self.ridge, mean, cov,
                     self.obs_noise, self.num_demos, meta)
