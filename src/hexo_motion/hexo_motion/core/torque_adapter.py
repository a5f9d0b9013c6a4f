"""PI^BB for the truly black-box case: the cost is the interaction torque the wearer feels.

Every rollout is one EXECUTED gait cycle (zero-force mode; the torque sensors report stiffness x
(reference - wearer)):

    cycle c:     execute  w_c = mean + eps_c,  eps_c ~ N(0, Sigma)         (one perturbed rollout)
    heel strike: S_c = mean_t sum_j tau_j(t)^2 of the cycle just walked   (Nm^2)
    every `update_every` cycles: PI^BB update of the mean from the last `reuse` rollouts,
                 perturbations re-expressed around the current mean: eps_k = w_k - mean.

The first cycle executes the unperturbed mean (its cost is the baseline). Credit (`credit`):

* "total": one scalar S_c per rollout, one set of eliteness probabilities for all weights.
* "per_basis" (default): each weight is judged by the torque of ITS joint where ITS basis is active,

      S_c,ji = sum_t a_i(z_t) tau_j(t)^2,   a_i(z_t) = phi_i(z_t) / sum_t phi_i(z_t)
      w_ji  <- w_ji + sum_k P_k,ji eps_k,ji,   P_k,ji = eliteness of S_k,ji over the rollouts

Why (and the measurement against "total"): docs/decisions.md, "Black-box mode: interaction
torque, reuse, per-basis credit".
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import cast

import numpy as np

from .pibb import cost_probabilities


class TorqueStateError(ValueError):
    """A persisted black-box adapter state that cannot be trusted (names the problem)."""


CREDITS = ("per_basis", "total")


@dataclass
class TorqueAdapterConfig:
    update_every: int = 4            # cycles (rollouts) between mean updates
    reuse: int = 12                  # most recent rollouts used by an update (>= update_every)
    exploration_scale: float = 0.5
    eliteness: float = 10.0
    covariance_decay: float = 0.95   # Sigma <- d^2 Sigma per update, floored
    covariance_floor: float = 1e-6
    credit: str = "per_basis"        # "per_basis" | "total" (module docstring)

    def __post_init__(self):
        if self.update_every < 2 or self.reuse < self.update_every:
            raise ValueError("need update_every >= 2 and reuse >= update_every")
        if self.credit not in CREDITS:
            raise ValueError(f"credit must be one of {CREDITS}, got {self.credit!r}")


@dataclass
class TorqueRollout:
    weights: np.ndarray
    cost: float                      # S_c (Nm^2)
    local: np.ndarray | None = None  # (J, N) S_c,ji for per-basis credit


class TorqueCostAdapter:
    """One leg; call `next_weights()` at each heel strike after `record_cost()` for the cycle walked."""

    def __init__(self, mean, exploration_cov, config: TorqueAdapterConfig | None = None, rng=None,
                 basis=None):
        self.config = config or TorqueAdapterConfig()
        self.mean = np.array(mean, dtype=float).reshape(-1)
        self.basis = basis                          # VonMisesBasis of the weights (per-basis credit)
        if self.config.credit == "per_basis":
            if basis is None:
                raise ValueError("per-basis credit needs the weights' basis (basis=...)")
            if self.mean.size % basis.num_basis:
                raise ValueError(f"{self.mean.size} weights are not a whole number of joints x {basis.num_basis} basis")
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

    def local_costs(self, phase, torques) -> np.ndarray:
        """(J, N) S_ji: joint j's squared torque averaged with basis i's activation over the cycle."""
        z = np.asarray(phase, dtype=float).reshape(-1)
        t = np.asarray(torques, dtype=float).reshape(z.size, -1)
        act = self.basis.values(np.mod(z, 1.0))                  # (T, N)
        act = act / np.maximum(act.sum(axis=0), 1e-300)
        return (t ** 2).T @ act

    def record_cycle(self, phase, torques) -> bool:
        """Score the cycle walked with `executing` from its samples: phase z_t in [0, 1) and the
        leg's interaction torques (T, J). Returns True when the mean was updated."""
        z = np.asarray(phase, dtype=float).reshape(-1)
        t = np.asarray(torques, dtype=float)
        if t.ndim != 2 or t.shape[0] != z.size:
            raise ValueError(f"torques of shape {t.shape} do not match {z.size} phase samples")
        if not np.all(np.isfinite(z)):
            raise ValueError("phase of the cycle is not finite")
        cost = self.cycle_cost(t)
        local = self.local_costs(z, t) if self.basis is not None else None
        return self._record(TorqueRollout(self.executing.copy(), cost, local))

    def record_cost(self, cost: float) -> bool:
        """Score the cycle walked with `executing` by its total cost alone ("total" credit only)."""
        if not np.isfinite(cost):
            raise ValueError(f"cycle cost must be finite, got {cost}")
        if self.config.credit != "total":
            raise ValueError("per-basis credit needs the cycle's phase and torques: use record_cycle()")
        return self._record(TorqueRollout(self.executing.copy(), float(cost)))

    def _record(self, rollout: TorqueRollout) -> bool:
        self.rollouts.append(rollout)
        self.cycles += 1
        if self.cycles % self.config.update_every or len(self.rollouts) < 2:
            return False
        eps = np.stack([r.weights for r in self.rollouts]) - self.mean      # (R, J*N)
        h = self.config.eliteness
        if self.config.credit == "total":
            p = cost_probabilities(np.array([r.cost for r in self.rollouts]), "eliteness", h)
            self.mean = self.mean + p @ eps
        else:
            # per-basis credit: every rollout has its local costs (record_cycle, load_state_dict check)
            local = np.stack(cast("list[np.ndarray]", [r.local for r in self.rollouts])
                             ).reshape(len(self.rollouts), -1)   # (R, J*N)
            p = np.column_stack([cost_probabilities(local[:, d], "eliteness", h) for d in range(local.shape[1])])
            self.mean = self.mean + np.sum(p * eps, axis=0)
        # Decay toward the floor: d^2 Sigma + (1 - d^2) floor I stays >= floor once Sigma is.
        d2 = self.config.covariance_decay ** 2
        self.cov = d2 * self.cov + (1.0 - d2) * self.config.covariance_floor * np.eye(self.mean.size)
        self.updates += 1
        return True

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict:
        """Everything needed to continue exactly: mean, exploration, the rollouts kept for reuse,
        the weights being executed, the counters and the RNG."""
        return {"mean": self.mean.tolist(), "cov": self.cov.tolist(), "executing": self.executing.tolist(),
                "cycles": self.cycles, "updates": self.updates, "credit": self.config.credit,
                "rollouts": [{"weights": r.weights.tolist(), "cost": r.cost,
                              "local": None if r.local is None else r.local.tolist()} for r in self.rollouts],
                "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        """Restore `state_dict()`; a state for another size, credit rule or with non-finite values
        raises TorqueStateError and changes nothing."""
        d = self.mean.size
        try:
            mean = np.asarray(state["mean"], dtype=float)
            cov = np.asarray(state["cov"], dtype=float)
            executing = np.asarray(state["executing"], dtype=float)
            rollouts = [TorqueRollout(np.asarray(r["weights"], dtype=float), float(r["cost"]),
                                      None if r.get("local") is None else np.asarray(r["local"], dtype=float))
                        for r in state["rollouts"]]
            cycles, updates, credit = int(state["cycles"]), int(state["updates"]), state["credit"]
            rng_state = state["rng"]
        except (KeyError, TypeError, ValueError) as err:
            raise TorqueStateError(f"black-box adapter state is incomplete or malformed ({err!r})") from None
        if credit != self.config.credit:
            raise TorqueStateError(f"black-box adapter state uses credit {credit!r}, this adapter {self.config.credit!r}")
        if mean.shape != (d,) or cov.shape != (d, d) or executing.shape != (d,) \
                or any(r.weights.shape != (d,) for r in rollouts):
            raise TorqueStateError(f"black-box adapter state is for another number of weights (expected {d})")
        values = [mean, cov, executing] + [r.weights for r in rollouts] + [r.local for r in rollouts if r.local is not None]
        if not all(np.all(np.isfinite(v)) for v in values) or not all(np.isfinite(r.cost) for r in rollouts):
            raise TorqueStateError("black-box adapter state has non-finite values")
        if self.config.credit == "per_basis" and any(r.local is None for r in rollouts):
            raise TorqueStateError("black-box adapter state lacks the per-basis costs of its rollouts")
        try:
            np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            raise TorqueStateError("black-box adapter state has an exploration covariance that is not "
                                   "positive definite") from None
        rng = np.random.default_rng()
        try:
            rng.bit_generator.state = rng_state
        except (TypeError, ValueError, KeyError) as err:
            raise TorqueStateError(f"black-box adapter state has an unusable RNG state ({err!r})") from None
        self.mean, self.cov, self.executing, self.rng = mean, cov, executing, rng
        self.rollouts = deque(rollouts[-self.config.reuse:], maxlen=self.config.reuse)
        self.cycles, self.updates = cycles, updates

    def next_weights(self) -> np.ndarray:
        """The perturbed weights to execute during the next cycle."""
        self.executing = self.rng.multivariate_normal(self.mean, self.cov, method="cholesky")
        return self.executing.copy()

