"""PI^BB for the truly black-box case: the cost is the interaction torque the wearer feels.

In tracking mode (core.online_adapter) the K rollouts are scored against a recorded cycle, which
only works because the "desired" trajectory (the wearer's own) is measured. When it is not, the
only signal is what the joint torque sensors report while the exoskeleton EXECUTES a reference:
stiffness x (reference - wearer) in zero-force mode. Then every rollout costs one real gait cycle:

    cycle c:     execute  w_c = mean + eps_c,  eps_c ~ N(0, Sigma)         (one perturbed rollout)
    heel strike: S_c = mean_t sum_j tau_j(t)^2 of the cycle just walked   (Nm^2)
    every `update_every` cycles: PI^BB update of the mean from the last `reuse` rollouts,
                 perturbations re-expressed around the current mean: eps_k = w_k - mean.

Reusing the earlier rollouts (Stulp & Sigaud's "reuse" of evaluated samples) makes each update use
more than `update_every` costs without walking more cycles; the eliteness weighting is scale free,
so the rollouts of slightly different means can share one update. The first cycle executes the
unperturbed mean so its cost is the baseline.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from .pibb import cost_probabilities


@dataclass
class TorqueAdapterConfig:
    update_every: int = 4            # cycles (rollouts) between mean updates
    reuse: int = 12                  # most recent rollouts used by an update (>= update_every)
    exploration_scale: float = 0.5
    eliteness: float = 10.0
    covariance_decay: float = 0.95   # Sigma <- d^2 Sigma per update, floored
    covariance_floor: float = 1e-6

    def __post_init__(self):
        if self.update_every < 2 or self.reuse < self.update_every:
            raise ValueError("need update_every >= 2 and reuse >= update_every")


@dataclass
class TorqueRollout:
    weights: np.ndarray
    cost: float


class TorqueCostAdapter:
    """One leg; call `next_weights()` at each heel strike after `record_cost()` for the cycle walked."""

    def __init__(self, mean, exploration_cov, config: TorqueAdapterConfig | None = None, rng=None):
        self.config = config or TorqueAdapterConfig()
        self.mean = np.array(mean, dtype=float).reshape(-1)
        self.cov = (np.asarray(exploration_cov, dtype=float) * self.config.exploration_scale
                    + self.config.covariance_floor * np.eye(self.mean.size))
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self.rollouts: deque[TorqueRollout] = deque(maxlen=self.config.reuse)
        self.executing = self.mean.copy()           # first cycle: the unperturbed mean (baseline)
        self.cycles = 0
        self.updates = 0

    @staticmethod
    def cycle_cost(torques: np.ndarray) -> float:
        """S = mean over samples of the summed squared interaction torque of the leg's joints (Nm^2)."""
        t = np.asarray(torques, dtype=float)
        if t.size == 0 or not np.all(np.isfinite(t)):
            raise ValueError("interaction torques of the cycle are empty or not finite")
        return float(np.mean(np.sum(t.reshape(t.shape[0], -1) ** 2, axis=1)))

    def record_cost(self, cost: float) -> bool:
        """Score the cycle walked with `executing`; returns True when the mean was updated."""
        if not np.isfinite(cost):
            raise ValueError(f"cycle cost must be finite, got {cost}")
        self.rollouts.append(TorqueRollout(self.executing.copy(), float(cost)))
        self.cycles += 1
        if self.cycles % self.config.update_every or len(self.rollouts) < 2:
            return False
        costs = np.array([r.cost for r in self.rollouts])
        eps = np.stack([r.weights for r in self.rollouts]) - self.mean
        p = cost_probabilities(costs, "eliteness", self.config.eliteness)
        self.mean = self.mean + p @ eps
        # Decay toward the floor: d^2 Sigma + (1 - d^2) floor I stays >= floor once Sigma is.
        d2 = self.config.covariance_decay ** 2
        self.cov = d2 * self.cov + (1.0 - d2) * self.config.covariance_floor * np.eye(self.mean.size)
        self.updates += 1
        return True

    def next_weights(self) -> np.ndarray:
        """The perturbed weights to execute during the next cycle."""
        self.executing = self.rng.multivariate_normal(self.mean, self.cov, method="cholesky")
        return self.executing.copy()

