"""The common task interface: a policy maps a parameter vector to a trajectory over E phase steps.

dmpbbo-style split between optimiser and task:

    optimiser.ask()  -> eps (K, P), candidates (K, P)        (PIBB or PI2)
    policy.rollouts(candidates)        -> trajectories (K, J, E)
    task.evaluate(trajectories, ...)   -> step costs (K, E), total costs (K,)
    optimiser.tell(costs)              (PIBB: totals; PI2: per-step costs, it needs the cost-to-go)

so ProMP + PI^BB and DMP + PI^2 run through the same loop (`run_adaptation`) and differ only in
the two objects plugged in. Parameters are stacked joint by joint, N per joint (the ProMP layout of
:mod:`hexo_motion.core.promp`).

Both policies are linear (ProMP: q = Phi w; DMP: q = A w + b, see `RhythmicDMP.linear_response`),
so `rollouts` is one matmul for all K candidates into a preallocated buffer (the returned array is
that buffer: copy it to keep it).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .basis import VonMisesBasis
from .costs import control_cost, immediate_cost
from .dmp import DMPState, RhythmicDMP
from .promp import fit_weights


def phase_grid(num_steps: int) -> np.ndarray:
    """E uniformly spaced phases z = t / E over one cycle (z = 1 is z = 0 of the next cycle)."""
    if int(num_steps) != num_steps or num_steps < 2:
        raise ValueError(f"num_steps E must be an integer >= 2, got {num_steps!r}")
    return np.arange(int(num_steps)) / int(num_steps)


def _as_joint_rows(values) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    v = v[None, :] if v.ndim == 1 else v
    if v.ndim != 2 or v.shape[1] < 2:
        raise ValueError(f"trajectory must be (E,) or (J, E) with E >= 2, got shape {np.shape(values)}")
    if not np.all(np.isfinite(v)):
        raise ValueError("trajectory contains NaN or infinite values")
    return v


class _LinearPolicy:
    """Shared machinery: q_j = A_j w_j + b_j, rolled out for K candidates at once."""

    num_joints: int
    num_basis: int
    num_steps: int
    initial_parameters: np.ndarray
    basis_values: np.ndarray    # (E, N): the basis vector g_t of every step (PI^2, control cost)

    @property
    def num_params(self) -> int:
        return self.num_joints * self.num_basis

    def _check_params(self, params) -> np.ndarray:
        p = np.asarray(params, dtype=float)
        p2 = p[None, :] if p.ndim == 1 else p
        if p2.ndim != 2 or p2.shape[1] != self.num_params:
            raise ValueError(f"parameters must be ({self.num_params},) or (K, {self.num_params}), got {p.shape}")
        return p2

    def rollouts(self, params) -> np.ndarray:
        """(K, J, E) trajectories of K parameter vectors (each subclass's linear map)."""
        raise NotImplementedError

    def trajectory(self, params) -> np.ndarray:
        """(J, E) trajectory of one parameter vector (a fresh array)."""
        return self.rollouts(np.asarray(params, dtype=float)[None, :]).copy()[0]


class ProMPPolicy(_LinearPolicy):
    """ProMP weights -> positions q_t = Phi(z_t)^T w per joint (Eq. 10 without the noise)."""

    def __init__(self, basis: VonMisesBasis, num_joints: int, num_steps: int, initial_weights):
        self.basis = basis
        self.num_joints = int(num_joints)
        self.num_basis = basis.num_basis
        self.num_steps = int(num_steps)
        self.basis_values = basis.values(phase_grid(num_steps))            # (E, N)
        self._design_t = np.ascontiguousarray(self.basis_values.T)          # (N, E), cached
        self.initial_parameters = self._check_params(initial_weights)[0].copy()
        self._buf = np.empty((0, self.num_steps))

    @classmethod
    def from_trajectory(cls, values, num_basis: int = 10, width: float = 0.25, ridge: float = 1e-2):
        """Fit (Eq. 8) the start weights to a trajectory (E,) or (J, E) sampled on phase_grid(E)."""
        v = _as_joint_rows(values)
        basis = VonMisesBasis(num_basis, width)
        w = fit_weights(phase_grid(v.shape[1]), v.T, basis, ridge)
        return cls(basis, v.shape[0], v.shape[1], w)

    @classmethod
    def from_promp(cls, promp, num_steps: int = 150):
        """The policy of a learnt :class:`~hexo_motion.core.promp.ProMP`: its basis, its mean weights."""
        return cls(promp.basis, promp.num_joints, num_steps, promp.mean_w)

    def rollouts(self, params) -> np.ndarray:
        p = self._check_params(params)
        k = p.shape[0]
        rows = k * self.num_joints
        if self._buf.shape[0] != rows:
            self._buf = np.empty((rows, self.num_steps))
        np.matmul(p.reshape(rows, self.num_basis), self._design_t, out=self._buf)
        return self._buf.reshape(k, self.num_joints, self.num_steps)


class DMPPolicy(_LinearPolicy):
    """Rhythmic DMP weights -> integrated positions over one cycle (q = A_j w_j + b_j per joint)."""

    def __init__(self, dmp: RhythmicDMP, states: list[DMPState], num_steps: int, initial_weights):
        self.dmp = dmp
        self.states = list(states)
        self.num_joints = len(self.states)
        self.num_basis = dmp.num_basis
        self.num_steps = int(num_steps)
        self.basis_values = dmp.forcing_basis(dmp.sample_phases(num_steps))      # (E, N)
        resp = [dmp.linear_response(s, num_steps) for s in self.states]
        self._a_t = np.ascontiguousarray(np.stack([a.T for a, _ in resp]))       # (J, N, E)
        self._b = np.stack([b for _, b in resp])                                 # (J, E)
        self.initial_parameters = self._check_params(initial_weights)[0].copy()

    @classmethod
    def from_trajectory(cls, values, num_basis: int = 20, width: float | None = None, substeps: int = 20):
        """LWR-fit one DMP per joint to a trajectory (E,) or (J, E) of one periodic cycle."""
        v = _as_joint_rows(values)
        dmp = RhythmicDMP(num_basis, width, substeps=substeps)
        fits = [dmp.fit(row) for row in v]
        w = np.concatenate([f[0] for f in fits])
        return cls(dmp, [f[1] for f in fits], v.shape[1], w)

    def rollouts(self, params) -> np.ndarray:
        p = self._check_params(params)
        k = p.shape[0]
        pj = p.reshape(k, self.num_joints, self.num_basis).transpose(1, 0, 2)   # (J, K, N)
        q = np.matmul(pj, self._a_t)                                             # (J, K, E)
        q += self._b[:, None, :]
        return q.transpose(1, 0, 2)


@dataclass
class TrackingTask:
    """Track a desired trajectory q^d (J, E): per-step cost r_t summed over joints (Eq. 13), plus an
    optional PI^2 control cost (Eq. 11-12, see costs.py; weight 0 = off, the paper's simulations).
    """

    target: np.ndarray
    control_weight: float = 0.0
    control_matrix: np.ndarray | None = None

    def __post_init__(self):
        self.target = _as_joint_rows(self.target).copy()
        self.target.setflags(write=False)              # the cached flat copy below must stay valid
        self._target_flat = self.target.reshape(-1).copy()
        self._target_sq = float(self._target_flat @ self._target_flat)
        if not np.isfinite(self.control_weight) or self.control_weight < 0:
            raise ValueError(f"control_weight must be finite and >= 0, got {self.control_weight!r}")

    def step_costs(self, trajectories, theta=None, eps=None, basis_values=None) -> np.ndarray:
        """(K, E): sum over joints of r_t (+ weighted control cost per step)."""
        q = np.asarray(trajectories)
        if q.ndim != 3 or q.shape[1:] != self.target.shape:
            raise ValueError(f"trajectories must be (K, {self.target.shape[0]}, {self.target.shape[1]}), got {q.shape}")
        step = immediate_cost(q, self.target).sum(axis=1)
        if self.control_weight:
            if theta is None or eps is None or basis_values is None:
                raise ValueError("a control cost needs theta, eps and the policy's basis_values")
            step += self.control_weight * control_cost(theta, eps, basis_values, self.control_matrix, per_step=True)
        return step

    def total_costs(self, trajectories) -> np.ndarray:
        """(K,): S_k = sum over joints and steps of r_t (Eq. 12 without control cost), the PI^BB hot
        path. Expanded as |q|^2 - 2 q.q^d + |q^d|^2 (two passes, no (K, J*E) temporary: ~2x faster
        than forming q - q^d); the round-off is ~1e-16 |q|^2, far below any cost difference that
        matters (tested against the direct form)."""
        q = np.asarray(trajectories)
        if q.ndim != 3 or q.shape[1:] != self.target.shape:
            raise ValueError(f"trajectories must be (K, {self.target.shape[0]}, {self.target.shape[1]}), got {q.shape}")
        qf = q.reshape(q.shape[0], -1)
        s = np.einsum("ij,ij->i", qf, qf)
        s -= 2.0 * (qf @ self._target_flat)
        s += self._target_sq
        return np.maximum(s, 0.0, out=s)

    def rmse(self, trajectory) -> np.ndarray:
        """Eq. 14 R, pooled over joints and time: (J, E) -> scalar, (K, J, E) -> (K,)."""
        d = immediate_cost(trajectory, self.target)
        return np.sqrt(d.mean(axis=(-2, -1)))


def run_adaptation(policy, task: TrackingTask, optimizer, num_updates: int, record_means: bool = False):
    """Run `num_updates` ask/rollout/evaluate/tell cycles; return R of the noise-free mean
    trajectory before the first and after every update, shape (num_updates + 1,) (and the means)."""
    needs_steps = getattr(optimizer, "needs_step_costs", False)
    use_control = task.control_weight > 0
    rmse = np.empty(num_updates + 1)
    means = [optimizer.mean.copy()] if record_means else None
    rmse[0] = task.rmse(policy.trajectory(optimizer.mean))
    for u in range(num_updates):
        eps, cand = optimizer.ask()
        traj = policy.rollouts(cand)
        if use_control:
            step = task.step_costs(traj, optimizer.mean, eps, policy.basis_values)
            optimizer.tell(step if needs_steps else step.sum(axis=1))
        elif needs_steps:
            optimizer.tell(task.step_costs(traj))
        else:
            optimizer.tell(task.total_costs(traj))
        rmse[u + 1] = task.rmse(policy.trajectory(optimizer.mean))
        if record_means:
            assert means is not None  # a list when record_means
            means.append(optimizer.mean.copy())
    return (rmse, np.array(means)) if record_means else rmse
