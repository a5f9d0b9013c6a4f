"""Online adaptation of one leg's ProMP weights with PI^BB, one update per gait cycle (paper Fig. 1).

At each heel strike of a leg the cycle that just ended (the wearer's MEASURED joint angles,
heel strike to heel strike) becomes the desired trajectory q^d of one PI^BB update:

    candidates  w_k = w + eps_k,  eps_k ~ N(0, Sigma),  k = 1..K          (Algorithm 1, line 2)
    rollouts    q_k(z_t) = Phi(z_t)^T w_k  on E uniform phase steps        (line 3)
    cost        S_k = sum_t sum_j (q_kj(z_t) - q^d_j(z_t))^2                (Eq. 13, summed, Eq. 12
                                                                            without control cost)
    update      w <- w + sum_k P_k eps_k                                   (Eq. 15-16)

The reported trajectory cost is R = sqrt(mean_t r_t) per joint (Eq. 14) of the weights before and
after the update on that cycle.

Decisions (the paper is silent):

* Exploration Sigma starts as the leg's block of the offline ProMP covariance, scaled by
  `exploration_scale`. Why: that covariance is exactly how much gait varies between the training
  wearers, so it explores the directions in which a new wearer is likely to differ, with the right
  relative size for hip and knee; an isotropic Sigma would waste rollouts on shapes no human makes.
  Reward-weighted covariance adaptation ("adapt") then focuses it; the floor keeps it alive.
* `iterations_per_cycle` PI^BB iterations (each K rollouts + one mean/covariance update) are run
  on each measured cycle, with the exploration covariance scaled by `exploration_scale`. The
  paper runs one iteration; we default to 20 with scale 4. Why: the rollouts are scored against
  the RECORDED cycle, not executed, so more iterations cost only computation (~0.2 ms each here),
  while one eliteness-weighted step of K = 50 samples in a 20-dim weight space moves only a
  fraction of the exploration radius. Measured, R_before of the left leg per cycle (rad):

  simulator's new wearers (model from train_1..3, median of 5 seeds, scale 1):
      iterations   new_short_light: cycle 1, 2, 3, 4 -> last 5     new_speed_changes: 1, 2, 3 -> last 5
      1            0.097 0.093 0.083 0.083 -> 0.035                0.030 0.029 0.029 -> 0.038
      5            0.097 0.063 0.041 0.038 -> 0.023                0.030 0.022 0.021 -> 0.033
      10           0.097 0.042 0.027 0.028 -> 0.019                0.030 0.019 0.020 -> 0.034
      20           0.097 0.030 0.021 0.023 -> 0.018                0.030 0.017 0.019 -> 0.027
  (exploration_scale 0.25-10 changed these by < 10 %; new_older_unstable's R, 0.06-0.15, is its
  own irregular steps and no setting lowers it);

  real gait, leave-one-subject-out over 10 held-out units (NONAN adults, gait-signature able-bodied
  and stroke subjects, FDA boys; `hexo-eval loso --grid`), units converged by the 3rd cycle
  (left/right leg, of 10):  1x1 0/0,  5x1 1/0,  10x1 3/1,  10x4 1/2,  20x1 8/6,  20x4 10/10,
  50x4 10/10. Every setting reached the paper's after-adaptation RMSE; 20 x 4 is the cheapest
  that converges by the 3rd cycle everywhere. `iterations_per_cycle: 1` is the paper's setting.
* `target_memory` m = 0.5: the desired trajectory of an update is not the last cycle alone but
  an average over recent cycles, target_c = (1 - m) q^d_c + m target_(c-1) (the paper: m = 0, the
  last cycle). Why: a person's steps differ by their own variability, and fitting each single
  step chases it: the next step differs again. For independent step-to-step scatter the average
  has (1 - m) / (1 + m) = 1/3 of its variance; a real change of gait still reaches the target
  within 2-3 cycles (weight 0.875 after three). Measured, m = 0 -> 0.5:
  real NONAN walks (`hexo-eval loso`, left leg), after-adaptation R hip/knee, young 0.021/0.030
  -> 0.020/0.025, middle-aged 0.024/0.028 -> 0.019/0.020; mean R over cycles 2.. -15 %; the
  convergence cycle unchanged (2nd), all 10 units still converge by the 3rd cycle; the
  phase-averaged units (one cycle repeated) do not change. The simulator's new wearers (the
  demo's recorded walks replayed through hexo-eval's code, both legs, 3 seeds, mean of hip and
  knee R over cycles 2..): short_light 0.025 -> 0.021, older_unstable 0.100 -> 0.095,
  speed_changes 0.031 -> 0.028 (the model alone: 0.100, 0.100, 0.042). m = 0.3 lies in between;
  m = 0.7 is slightly better late but worse early (older_unstable cycles 2-4: 0.158 vs 0.123).
  R_before and R_after are still reported against the measured cycle (Eq. 14: what the wearer
  did); the optimizer's cost is against the target.
* Converged: the update's relative improvement (R_before - R_after) / R_before was below
  `converged_improvement` for `converged_patience` consecutive updates (the weights already fit the
  wearer's new cycles about as well as one update can make them).

Bad cycles are refused with a reason and change nothing: NaN/inf samples, gaps between samples
longer than `max_gap`, too few samples, or a duration outside [min_cycle, max_cycle].
"""
from __future__ import annotations

import json
import os
import tempfile
import time
from collections import Counter
from dataclasses import asdict, dataclass, field

import numpy as np

from .basis import VonMisesBasis
from .costs import trajectory_rmse
from .cycles import phase_from_times, resample_cycle
from .pibb import PIBB, PIBBConfig

STATE_FORMAT = "hexo-pibb-adapter-state"
STATE_VERSION = 1


class AdapterStateError(ValueError):
    """A persisted adapter state that cannot be trusted (names the file and the problem)."""


class CycleRejected(ValueError):
    """A finished cycle that must not drive an update (the message is the reason)."""


@dataclass
class AdapterConfig:
    num_steps: int = 150                    # E phase steps per cycle
    iterations_per_cycle: int = 20
    exploration_scale: float = 4.0
    min_cycle: float = 0.4                  # s
    max_cycle: float = 3.0                  # s
    max_gap: float = 0.05                   # s between consecutive samples
    min_samples: int = 20
    target_memory: float = 0.5              # weight of earlier cycles in the update's target (0 = paper)
    converged_improvement: float = 0.05
    converged_patience: int = 2
    pibb: PIBBConfig = field(default_factory=lambda: PIBBConfig(num_rollouts=50, exploration="adapt",
                                                                adaptation_rate=0.5, covariance_floor=1e-6))

    def __post_init__(self):
        if isinstance(self.pibb, dict):
            self.pibb = PIBBConfig(**self.pibb)
        if self.num_steps < 2 or self.iterations_per_cycle < 1 or self.min_samples < 2:
            raise ValueError("num_steps >= 2, iterations_per_cycle >= 1 and min_samples >= 2 are required")
        if not 0 < self.min_cycle < self.max_cycle:
            raise ValueError(f"need 0 < min_cycle < max_cycle, got {self.min_cycle}, {self.max_cycle}")
        if not self.exploration_scale > 0:
            raise ValueError("exploration_scale must be positive")
        if not 0.0 <= self.target_memory < 1.0:
            raise ValueError(f"target_memory must be in [0, 1), got {self.target_memory}")


@dataclass
class AdaptationResult:
    leg: str
    update_index: int
    cycle_index: int
    cost_before: np.ndarray                 # per joint R (rad), weights before, on this cycle
    cost_after: np.ndarray
    weights: np.ndarray                     # new mean weights of the leg (J_leg * N,)
    update_time: float                      # s of computation
    converged: bool
    num_rollouts: int
    num_steps: int

    @property
    def total_before(self) -> float:
        return float(np.sqrt(np.mean(self.cost_before ** 2)))

    @property
    def total_after(self) -> float:
        return float(np.sqrt(np.mean(self.cost_after ** 2)))


def validate_cycle(times, q, config: AdapterConfig, t_start: float, t_end: float) -> None:
    """Raise CycleRejected with the reason when the cycle must not be used."""
    times = np.asarray(times, dtype=float)
    q = np.asarray(q, dtype=float)
    duration = t_end - t_start
    if times.size < config.min_samples:
        raise CycleRejected(f"only {times.size} samples in the cycle (need {config.min_samples})")
    if not (config.min_cycle <= duration <= config.max_cycle):
        raise CycleRejected(f"cycle duration {duration:.3f} s outside [{config.min_cycle}, {config.max_cycle}] s")
    if not np.all(np.isfinite(q)) or not np.all(np.isfinite(times)):
        raise CycleRejected("cycle contains NaN or infinite joint angles")
    edges = np.concatenate([[t_start], times, [t_end]])
    gap = float(np.max(np.diff(edges)))
    if gap > config.max_gap:
        raise CycleRejected(f"gap of {gap * 1000:.0f} ms in the joint data (max {config.max_gap * 1000:.0f} ms)")
    if np.any(np.diff(times) <= 0):
        raise CycleRejected("sample times are not strictly increasing")


class CycleTarget:
    """The desired trajectory of the next update: an exponential average of resampled cycles.

    target <- (1 - memory) * cycle + memory * target; the first cycle is taken as it is.
    memory = 0 is the paper's rule (the last cycle only)."""

    def __init__(self, memory: float = 0.0):
        if not 0.0 <= memory < 1.0:
            raise ValueError(f"target memory must be in [0, 1), got {memory}")
        self.memory = float(memory)
        self.value: np.ndarray | None = None

    def add(self, cycle: np.ndarray) -> np.ndarray:
        cycle = np.asarray(cycle, dtype=float)
        if self.value is None:
            self.value = cycle.copy()
        else:
            self.value = (1.0 - self.memory) * cycle + self.memory * self.value
        return self.value


class LegAdapter:
    """PI^BB on the weights of one leg's joints (stacked joint by joint, N per joint)."""

    def __init__(self, leg: str, joint_names, basis: VonMisesBasis, mean, exploration_cov,
                 config: AdapterConfig | None = None, rng=None):
        self.leg = leg
        self.joint_names = list(joint_names)
        self.basis = basis
        self.config = config or AdapterConfig()
        # + floor * I: PI^BB's covariance adaptation keeps Sigma above its floor only if it starts there.
        cov = np.asarray(exploration_cov, dtype=float) * self.config.exploration_scale
        cov = cov + self.config.pibb.covariance_floor * np.eye(cov.shape[0])
        self.optimizer = PIBB(mean, cov, self.config.pibb, rng=rng)
        self.cycle_index = 0
        self._updates = 0
        self.history: list[dict] = []
        self.target = CycleTarget(self.config.target_memory)
        self._phi = basis.values(np.arange(self.config.num_steps) / self.config.num_steps)   # (E, N)

    @property
    def weights(self) -> np.ndarray:
        return self.optimizer.mean.copy()

    @property
    def updates(self) -> int:
        """Cycle updates done (each `iterations_per_cycle` PI^BB iterations)."""
        return self._updates

    def trajectories(self, weights: np.ndarray) -> np.ndarray:
        """(..., J, E) joint trajectories of weight vectors (..., J*N) on the E phase steps."""
        w = np.asarray(weights).reshape(weights.shape[:-1] + (len(self.joint_names), self.basis.num_basis))
        return w @ self._phi.T

    def joint_costs(self, weights: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """Per joint R (Eq. 14) of `weights` against `desired` (E, J)."""
        return trajectory_rmse(self.trajectories(weights), desired.T, axis=-1)

    def update_on_resampled(self, desired: np.ndarray, cycle_index: int | None = None) -> AdaptationResult:
        """One (or `iterations_per_cycle`) PI^BB update for a measured cycle resampled to (E, J).

        The optimizer's target is CycleTarget's average of this and earlier cycles; the reported
        R before/after are against this measured cycle."""
        desired = np.asarray(desired, dtype=float)
        E, J = self.config.num_steps, len(self.joint_names)
        if desired.shape != (E, J):
            raise CycleRejected(f"resampled cycle has shape {desired.shape}, expected ({E}, {J})")
        start = time.perf_counter()
        before = self.joint_costs(self.optimizer.mean, desired)
        goal = self.target.add(desired)
        goal_before = self.joint_costs(self.optimizer.mean, goal)
        target = goal.T[None]                                     # (1, J, E)
        for _ in range(self.config.iterations_per_cycle):
            eps, candidates = self.optimizer.ask()
            err = self.trajectories(candidates) - target          # (K, J, E)
            self.optimizer.tell(np.einsum("kje,kje->k", err, err))
        after = self.joint_costs(self.optimizer.mean, desired)
        goal_after = self.joint_costs(self.optimizer.mean, goal)
        elapsed = time.perf_counter() - start
        self._updates += 1
        self.cycle_index = self.cycle_index + 1 if cycle_index is None else cycle_index
        # Converged = the update no longer improves the fit to its own target.
        improvement = float((np.sqrt(np.mean(goal_before ** 2)) - np.sqrt(np.mean(goal_after ** 2)))
                            / max(np.sqrt(np.mean(goal_before ** 2)), 1e-12))
        self.history.append({"cycle": self.cycle_index, "before": before.tolist(), "after": after.tolist(),
                             "improvement": improvement})
        recent = self.history[-self.config.converged_patience:]
        converged = (len(recent) == self.config.converged_patience
                     and all(h["improvement"] < self.config.converged_improvement for h in recent))
        return AdaptationResult(self.leg, self._updates, self.cycle_index, before, after,
                                self.weights, elapsed, converged, self.config.pibb.num_rollouts, E)

    def update_on_cycle(self, times, q, t_start: float, t_end: float, cycle_index: int | None = None) -> AdaptationResult:
        """Validate, resample (heel strike at t_start, next at t_end) and update. Raises CycleRejected."""
        validate_cycle(times, q, self.config, t_start, t_end)
        try:
            z = phase_from_times(times, t_start, t_end)
        except ValueError as err:            # e.g. a sample on the closing heel strike
            raise CycleRejected(str(err)) from None
        return self.update_on_resampled(resample_cycle(q, self.config.num_steps, phase=z), cycle_index)

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict:
        return {"leg": self.leg, "joint_names": self.joint_names, "num_basis": self.basis.num_basis,
                "width": self.basis.width, "cycle_index": self.cycle_index, "updates": self._updates,
                "optimizer": self.optimizer.state_dict(include_rng=True), "history": self.history[-50:],
                "target": None if self.target.value is None else self.target.value.tolist()}

    def load_state_dict(self, state: dict) -> None:
        if state.get("joint_names") != self.joint_names or state.get("num_basis") != self.basis.num_basis:
            raise AdapterStateError(f"state of leg {state.get('leg')!r} is for joints {state.get('joint_names')} "
                                    f"x {state.get('num_basis')} basis, this adapter has {self.joint_names} "
                                    f"x {self.basis.num_basis}")
        try:
            opt = PIBB.from_state_dict(state["optimizer"])
        except (ValueError, TypeError, KeyError) as err:
            raise AdapterStateError(f"optimizer state of leg {self.leg}: {err}") from None
        if opt.dim != self.optimizer.dim:
            raise AdapterStateError(f"optimizer state of leg {self.leg} has {opt.dim} weights, expected {self.optimizer.dim}")
        target = state.get("target")
        if target is not None:
            try:
                target = np.asarray(target, dtype=float)
            except (ValueError, TypeError):
                raise AdapterStateError(f"target of leg {self.leg} is not a numeric array") from None
            shape = (self.config.num_steps, len(self.joint_names))
            if target.shape != shape or not np.all(np.isfinite(target)):
                raise AdapterStateError(f"target of leg {self.leg} has shape {target.shape} or non-finite values, "
                                        f"expected finite {shape}")
        self.optimizer = opt
        self.target.value = target
        self.cycle_index = int(state.get("cycle_index", 0))
        self._updates = int(state.get("updates", 0))
        self.history = list(state.get("history", []))


def save_adapter_state(path: str, adapters: dict[str, LegAdapter], extra: dict | None = None,
                       torque: dict | None = None) -> None:
    """Write every leg's state atomically (temp file in the same folder, fsync, rename).
    `torque`: the legs' black-box adapters (core.torque_adapter), kept under their own key."""
    doc = {"format": STATE_FORMAT, "version": STATE_VERSION, "saved_at": time.time(),
           "legs": {leg: a.state_dict() for leg, a in adapters.items()}, "extra": extra or {}}
    if torque:
        doc["torque"] = {leg: t.state_dict() for leg, t in torque.items()}
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".adapter-state-", dir=folder)
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(doc, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_adapter_state(path: str, adapters: dict[str, LegAdapter], torque: dict | None = None) -> dict:
    """Restore every leg from `path`; a corrupt or mismatching file raises AdapterStateError.
    `torque` adapters are restored when the file has their state (a file written in tracking
    mode has none: they then start from the model)."""
    try:
        with open(path) as fh:
            doc = json.load(fh)
    except json.JSONDecodeError as err:
        raise AdapterStateError(f"{path}: not valid JSON ({err}); refusing to reset the adaptation silently") from None
    if not isinstance(doc, dict) or doc.get("format") != STATE_FORMAT:
        raise AdapterStateError(f"{path}: not a {STATE_FORMAT} file")
    if doc.get("version") != STATE_VERSION:
        raise AdapterStateError(f"{path}: state version {doc.get('version')!r}, this build reads {STATE_VERSION}")
    legs = doc.get("legs", {})
    missing = sorted(set(adapters) - set(legs))
    if missing:
        raise AdapterStateError(f"{path}: no state for legs {missing}")
    for leg, adapter in adapters.items():
        try:
            adapter.load_state_dict(legs[leg])
        except AdapterStateError as err:
            raise AdapterStateError(f"{path}: {err}") from None
        if not np.all(np.isfinite(adapter.optimizer.mean)):
            raise AdapterStateError(f"{path}: leg {leg} weights are not finite")
    saved = doc.get("torque") or {}
    for leg, t in (torque or {}).items():
        if leg in saved:
            try:
                t.load_state_dict(saved[leg])
            except ValueError as err:
                raise AdapterStateError(f"{path}: leg {leg}: {err}") from None
    return doc.get("extra", {})


def asdict_config(config: AdapterConfig) -> dict:
    return asdict(config)


class SampleRejected(ValueError):
    """A joint sample that must not enter a cycle buffer; ``reason`` is a short counter name
    (``duplicate_joint``, ``missing_joint``, ``unknown_joint``, ``length_mismatch``,
    ``non_finite_position``, ``position_out_of_range``, ``non_finite_effort``,
    ``effort_out_of_range``), the message the detail."""

    def __init__(self, reason: str, detail: str):
        super().__init__(detail)
        self.reason = reason


def select_joint_sample(names, position, effort, joints, *, max_position: float = 3.2,
                        max_effort: float = 500.0, need_effort: bool = False):
    """The positions and efforts of `joints` (in that order) from one JointState's fields, or
    SampleRejected with the reason.

    Names must be unique and known (every name one of `joints`), every joint of `joints` present;
    `position` as long as `names`; `effort` as long as `names` or empty. Positions must be finite
    within +-`max_position` rad. Efforts (interaction torque) are checked the same way against
    `max_effort` Nm only when `need_effort` (the black-box mode learns from them); otherwise a
    missing or non-finite effort becomes NaN (not used)."""
    names = [str(n) for n in names]
    if len(set(names)) != len(names):               # (linear: a huge name list must not stall the node)
        dup = sorted(n for n, k in Counter(names).items() if k > 1)
        raise SampleRejected("duplicate_joint", f"joint names repeated: {[d[:40] for d in dup[:4]]}")
    known = set(joints)
    unknown = [n for n in names if n not in known]
    if unknown:
        raise SampleRejected("unknown_joint", f"unknown joints {[u[:40] for u in unknown[:4]]} "
                                              f"(expected {list(joints)})")
    missing = [j for j in joints if j not in names]
    if missing:
        raise SampleRejected("missing_joint", f"joints {missing} missing from {names}")
    if len(position) != len(names):
        raise SampleRejected("length_mismatch", f"{len(position)} positions for {len(names)} names")
    if len(effort) not in (0, len(names)):
        raise SampleRejected("length_mismatch", f"{len(effort)} efforts for {len(names)} names")
    order = [names.index(j) for j in joints]
    pos = np.asarray(position, dtype=float)[order]
    if not np.all(np.isfinite(pos)):
        raise SampleRejected("non_finite_position", f"positions {pos.tolist()}")
    if np.any(np.abs(pos) > max_position):
        raise SampleRejected("position_out_of_range", f"positions {pos.tolist()} beyond +-{max_position} rad")
    eff = np.asarray(effort, dtype=float)[order] if len(effort) else np.full(len(joints), np.nan)
    if need_effort:
        if not np.all(np.isfinite(eff)):
            raise SampleRejected("non_finite_effort", f"efforts {eff.tolist()}")
        if np.any(np.abs(eff) > max_effort):
            raise SampleRejected("effort_out_of_range", f"efforts {eff.tolist()} beyond +-{max_effort} Nm")
    else:
        eff = np.where(np.isfinite(eff), eff, np.nan)
    return pos, eff
