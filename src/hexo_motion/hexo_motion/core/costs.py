"""Rollout costs for PI^BB / PI^2 (paper Eq. 11-14).

Tracking cost (Eq. 13-14), vectorised over any leading axes (K rollouts, J joints), time last:

    r_t = (q_t - q^d_t)^2                     immediate_cost(q, q_desired)        -> (..., E)
    R   = sqrt(1/E sum_t r_t)                 trajectory_rmse(q, q_desired)       -> (...)

Control cost (Eq. 11-12). As printed, Eq. 12 is
    S_k = sum_t r_t,k + 1/2 sum_t (omega + M_t,k eps_k)^T
which is not a scalar (the quadratic form's "R (omega + M eps)" factor is missing), and Eq. 11
writes J^-1 for a matrix that the text calls a metric. Both are transcriptions of PI^2
(Theodorou et al. 2010, Eq. 8-9, the paper's own cited source), where the per-step cost of a rollout
with parameters theta and exploration eps is

    M_t   = R^-1 g_t g_t^T / (g_t^T R^-1 g_t)          (projection of eps onto the basis vector g_t,
                                                         the range of Phi_t, in the metric R^-1)
    c_t   = 1/2 (theta + M_t eps)^T R (theta + M_t eps)

with R the (positive definite) control-cost matrix and g_t the basis vector at step t. That is what
we implement: control_cost() returns sum_t c_t for every rollout, and rollout_cost() adds it to the
tracking term with a weight (default 0, i.e. OFF; why: docs/decisions.md, "Control cost: Eq. 11-12
read as PI^2's"). The closed form used (M_t never materialised, exact for
any SPD R):

    (theta + M eps)^T R (theta + M eps)
        = theta^T R theta + 2 (g.theta)(g.eps)/s + (g.eps)^2/s,     s = g^T R^-1 g

because R M_t = g g^T / s and M_t^T R M_t = g g^T / s. Several joints: the sum over joints, each
joint with its own slice of theta and eps and the shared basis.
"""
from __future__ import annotations

import numpy as np


def immediate_cost(q, q_desired) -> np.ndarray:
    """Eq. 13, r_t = (q_t - q^d_t)^2, broadcast (e.g. q (K, J, E) against q_desired (J, E))."""
    q = np.asarray(q, dtype=float)
    qd = np.asarray(q_desired, dtype=float)
    try:
        d = q - qd
    except ValueError:
        raise ValueError(f"trajectory shape {q.shape} does not broadcast against desired {qd.shape}") from None
    return d * d


def trajectory_rmse(q, q_desired, axis=-1) -> np.ndarray:
    """Eq. 14, R = sqrt(mean_t r_t) along `axis` (time by default; pass (-2, -1) to pool joints)."""
    return np.sqrt(np.mean(immediate_cost(q, q_desired), axis=axis))


def _split_joints(vec: np.ndarray, num_basis: int) -> np.ndarray:
    if vec.shape[-1] % num_basis:
        raise ValueError(f"parameter length {vec.shape[-1]} is not a multiple of the {num_basis} basis functions")
    return vec.reshape(vec.shape[:-1] + (vec.shape[-1] // num_basis, num_basis))


def control_cost(theta, eps, basis_values, control_matrix=None, per_step: bool = False) -> np.ndarray:
    """PI^2 control cost sum_t 1/2 (theta + M_t eps)^T R (theta + M_t eps) for every rollout.

    theta (J*N,) the mean parameters, eps (K, J*N) the perturbations, basis_values g (E, N) (the
    basis vector of every step; shared by the J joints), control_matrix R (N, N) SPD per joint
    (default identity). Returns (K,) or, with per_step=True, (K, E) per-step costs c_t.
    """
    g = np.asarray(basis_values, dtype=float)
    if g.ndim != 2:
        raise ValueError(f"basis_values must be (E, N), got shape {g.shape}")
    n = g.shape[1]
    th = _split_joints(np.asarray(theta, dtype=float), n)       # (J, N)
    ep = _split_joints(np.atleast_2d(np.asarray(eps, dtype=float)), n)  # (K, J, N)
    if ep.shape[1:] != th.shape:
        raise ValueError(f"eps joints/basis {ep.shape[1:]} do not match theta {th.shape}")
    r: np.ndarray
    if control_matrix is None:
        r = np.eye(n)
        r_inv = r
    else:
        r = np.asarray(control_matrix, dtype=float)
        if r.shape != (n, n):
            raise ValueError(f"control_matrix R must be ({n}, {n}), got {r.shape}")
        try:
            np.linalg.cholesky(r)
        except np.linalg.LinAlgError:
            raise ValueError("control_matrix R must be symmetric positive definite") from None
        r_inv = np.linalg.inv(r)
    s = np.einsum("tn,nm,tm->t", g, r_inv, g)                     # (E,)
    theta_r_theta = np.einsum("jn,nm,jm->", th, r, th)            # scalar (summed over joints)
    g_theta = th @ g.T                                            # (J, E)
    g_eps = ep @ g.T                                              # (K, J, E)
    step = 0.5 * (theta_r_theta + np.sum((2.0 * g_theta + g_eps) * g_eps, axis=1) / s)  # (K, E)
    return step if per_step else step.sum(axis=-1)


def rollout_cost(q, q_desired, theta=None, eps=None, basis_values=None, control_weight: float = 0.0,
                 control_matrix=None) -> np.ndarray:
    """Eq. 12 with the PI^2 reading: S_k = sum_{t,j} r_t + control_weight * control cost. (K,)."""
    r = immediate_cost(q, q_desired)
    s = r.reshape(r.shape[0], -1).sum(axis=1)
    if control_weight:
        if theta is None or eps is None or basis_values is None:
            raise ValueError("control_weight > 0 needs theta, eps and basis_values")
        s = s + control_weight * control_cost(theta, eps, basis_values, control_matrix)
    return s
