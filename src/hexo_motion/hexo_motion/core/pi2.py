"""PI^2, policy improvement with path integrals (Theodorou, Buchli & Schaal 2010, Table 1): the
paper's baseline optimiser for the DMP. Same ask/tell shape as :class:`~hexo_motion.core.pibb.PIBB`,
but tell() takes PER-STEP costs (K, E), because PI^2 weights every time step separately:

    S_{t,k}   = sum_{j >= t} c_{j,k}                      cost-to-go of rollout k from step t
    P_{t,k}   = exp(-h (S_{t,k} - min_k) / (max_k - min_k)) / sum_k      (per step; eliteness h = 10,
                the scale-free form Theodorou et al. use with lambda set from the cost range)
    d_t       = sum_k P_{t,k} M_t eps_k,  M_t = R^-1 g_t g_t^T / (g_t^T R^-1 g_t)
    [dtheta]_i = sum_t (E - t) g_{t,i} [d_t]_i / sum_t (E - t) g_{t,i}     time- and basis-weighted
    theta    <- theta + dtheta

g_t is the basis vector of step t (the DMP's normalised kernels psi / sum psi), R the control-cost
matrix (identity by default), applied per joint with a shared cost (the multi-DOF PI^2 of
Theodorou et al.: every DOF is updated from the same total cost). The (E - t) factor gives early
steps, whose cost-to-go covers more of the rollout, more weight; it can be switched off.
Exploration is constant within a rollout (one eps_k per rollout, as in the paper's experiments
and Stulp's implementations) and either fixed or decayed (Sigma <- d^2 Sigma) per update.
Control costs, when wanted, are part of the per-step costs the task computes (costs.control_cost).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .pibb import _check_covariance


@dataclass
class PI2Config:
    num_rollouts: int = 50
    eliteness: float = 10.0
    exploration: str = "fixed"       # or "decay"
    decay: float = 0.9
    time_weighting: bool = True

    def __post_init__(self):
        if int(self.num_rollouts) != self.num_rollouts or self.num_rollouts < 2:
            raise ValueError(f"num_rollouts K must be an integer >= 2, got {self.num_rollouts!r}")
        if self.exploration not in ("fixed", "decay"):
            raise ValueError(f"PI^2 exploration must be 'fixed' or 'decay', got {self.exploration!r}")
        if not 0.0 < self.decay <= 1.0:
            raise ValueError(f"decay d must be in (0, 1], got {self.decay!r}")
        if not np.isfinite(self.eliteness) or self.eliteness < 0:
            raise ValueError(f"eliteness h must be finite and >= 0, got {self.eliteness!r}")


def step_probabilities(step_costs, h: float = 10.0) -> np.ndarray:
    """(K, E) per-step probabilities from per-step costs via the cost-to-go (columns sum to 1)."""
    c = np.asarray(step_costs, dtype=float)
    if c.ndim != 2 or not np.all(np.isfinite(c)):
        raise ValueError(f"step costs must be a finite (K, E) array, got shape {c.shape}")
    s = np.cumsum(c[:, ::-1], axis=1)[:, ::-1]                  # cost-to-go S_{t,k}
    lo = s.min(axis=0)
    rng = s.max(axis=0) - lo
    rng[rng <= 0.0] = np.inf                                    # flat column -> uniform weights
    p = np.exp(-h * (s - lo) / rng)
    p /= p.sum(axis=0)
    return p


class _Projection:
    """Cached pieces of M_t and of the time/basis averaging for a fixed basis (E, N)."""

    def __init__(self, basis_values, control_matrix=None, time_weighting=True):
        g = np.asarray(basis_values, dtype=float)
        if g.ndim != 2:
            raise ValueError(f"basis_values must be (E, N), got {g.shape}")
        e, n = g.shape
        r_inv = np.eye(n) if control_matrix is None else np.linalg.inv(np.asarray(control_matrix, float))
        self.g = g
        self.r_inv_g = g @ r_inv.T                                        # (E, N): R^-1 g_t
        self.s = np.einsum("tn,tn->t", g, self.r_inv_g)                   # g^T R^-1 g
        tw = (e - np.arange(e)) if time_weighting else np.ones(e)
        w = tw[:, None] * g                                               # (E, N)
        self.avg = w / w.sum(axis=0)                                      # columns sum to 1


def pi2_update(mean, eps, step_costs, basis_values, config: PI2Config | None = None,
               control_matrix=None, _proj: _Projection | None = None):
    """One PI^2 mean update as a pure function: (new_mean, delta, probabilities (K, E))."""
    cfg = config or PI2Config()
    proj = _proj or _Projection(basis_values, control_matrix, cfg.time_weighting)
    eps = np.asarray(eps, dtype=float)
    k, dim = eps.shape
    n = proj.g.shape[1]
    if dim % n:
        raise ValueError(f"parameter length {dim} is not a multiple of the {n} basis functions")
    p = step_probabilities(step_costs, cfg.eliteness)                  # (K, E)
    if p.shape[0] != k or p.shape[1] != proj.g.shape[0]:
        raise ValueError(f"step costs {p.shape} do not match {k} rollouts x {proj.g.shape[0]} steps")
    a = (p.T @ eps).reshape(p.shape[1], dim // n, n)                   # (E, J, N): sum_k P eps
    coef = np.einsum("tjn,tn->tj", a, proj.g) / proj.s[:, None]        # g^T a / s
    d_t = coef[:, :, None] * proj.r_inv_g[:, None, :]                  # (E, J, N): M_t sum_k P eps
    delta = np.einsum("tjn,tn->jn", d_t, proj.avg).reshape(dim)
    return np.asarray(mean, dtype=float) + delta, delta, p


class PI2:
    """Stateful PI^2: ask() -> (eps, candidates); tell(step_costs (K, E)) updates the mean."""

    needs_step_costs = True

    def __init__(self, mean, covariance, basis_values, config: PI2Config | None = None, rng=None,
                 control_matrix=None):
        self.config = config or PI2Config()
        self.mean = np.array(mean, dtype=float).ravel()
        self.dim = self.mean.size
        self.covariance = _check_covariance(covariance, self.dim)
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self._proj = _Projection(basis_values, control_matrix, self.config.time_weighting)
        if self.dim % self._proj.g.shape[1]:
            raise ValueError(f"mean length {self.dim} is not a multiple of {self._proj.g.shape[1]} basis functions")
        self._chol_t = np.linalg.cholesky(self.covariance).T.copy()
        k = self.config.num_rollouts
        self._z = np.empty((k, self.dim))
        self._eps = np.empty((k, self.dim))
        self._cand = np.empty((k, self.dim))
        self.updates = 0
        self._asked = False

    def ask(self):
        self.rng.standard_normal(out=self._z)
        np.matmul(self._z, self._chol_t, out=self._eps)
        np.add(self._eps, self.mean, out=self._cand)
        self._asked = True
        return self._eps, self._cand

    def tell(self, step_costs):
        if not self._asked:
            raise RuntimeError("tell() called without a preceding ask(): no perturbations to weight")
        new_mean, delta, p = pi2_update(self.mean, self._eps, step_costs, None, self.config, _proj=self._proj)
        self.mean = new_mean
        if self.config.exploration == "decay":
            self.covariance *= self.config.decay ** 2
            self._chol_t *= self.config.decay
        self.updates += 1
        self._asked = False
        return delta, p
