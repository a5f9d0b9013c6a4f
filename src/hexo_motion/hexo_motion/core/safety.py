"""Safety envelope of the reference sent to the motors: joint limits and the trust region.

Everything the generator emits passes through here; every intervention is counted so the node can
report it (never silent). Two mechanisms:

* JointLimits: hard position range and velocity magnitude per joint (from config). Positions are
  clamped into the range; velocities are clamped to +-max, and set to 0 where the position was
  clamped and the velocity points further out (a clamped position cannot move outward).
* TrustRegion: adapted ProMP weights may move at most `max_distance` (Mahalanobis, in units of the
  offline-learned weight distribution) from the learned mean. Further out, they are pulled back
  radially onto the boundary. Why radial: it keeps the direction of the adaptation (the shape
  change PI^BB found) and only limits its size, and it is a closed form (one solve with the cached
  Cholesky factor).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class JointLimits:
    """Per-joint position range (rad) and velocity bound (rad/s)."""

    joint_names: list[str]
    position_min: np.ndarray
    position_max: np.ndarray
    velocity_max: np.ndarray

    def __post_init__(self):
        n = len(self.joint_names)
        for name in ("position_min", "position_max", "velocity_max"):
            value = np.asarray(getattr(self, name), dtype=float).reshape(-1)
            if value.shape != (n,):
                raise ValueError(f"JointLimits.{name} has {value.size} entries, expected {n} (one per joint)")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"JointLimits.{name} must be finite, got {value.tolist()}")
            setattr(self, name, value)
        if np.any(self.position_min >= self.position_max):
            bad = [j for j, lo, hi in zip(self.joint_names, self.position_min, self.position_max) if lo >= hi]
            raise ValueError(f"JointLimits: position_min must be below position_max for {bad}")
        if np.any(self.velocity_max <= 0):
            raise ValueError("JointLimits.velocity_max must be positive")

    @classmethod
    def from_dict(cls, joint_names, limits: dict) -> "JointLimits":
        """Build from a config mapping {joint: {position_min, position_max, velocity_max}}."""
        missing = [j for j in joint_names if j not in limits]
        if missing:
            raise ValueError(f"joint limits missing for joints {missing}")
        rows = [limits[j] for j in joint_names]
        try:
            return cls(list(joint_names),
                       np.array([float(r["position_min"]) for r in rows]),
                       np.array([float(r["position_max"]) for r in rows]),
                       np.array([float(r["velocity_max"]) for r in rows]))
        except KeyError as err:
            raise ValueError(f"joint limits entry lacks key {err}") from None

    def clamp(self, position: np.ndarray, velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (position, velocity, violated) with `violated` a per-joint bool mask."""
        position = np.asarray(position, dtype=float)
        velocity = np.asarray(velocity, dtype=float)
        pos = np.clip(position, self.position_min, self.position_max)
        vel = np.clip(velocity, -self.velocity_max, self.velocity_max)
        low, high = position < self.position_min, position > self.position_max
        vel = np.where((low & (vel < 0)) | (high & (vel > 0)), 0.0, vel)
        violated = low | high | (np.abs(velocity) > self.velocity_max) | ~np.isfinite(position) | ~np.isfinite(velocity)
        return pos, vel, violated


@dataclass
class TrustRegion:
    """Mahalanobis ball of radius `max_distance` around the learned weight mean."""

    mean: np.ndarray
    covariance: np.ndarray
    max_distance: float
    _chol: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        self.mean = np.asarray(self.mean, dtype=float)
        self.covariance = np.asarray(self.covariance, dtype=float)
        if self.covariance.shape != (self.mean.size, self.mean.size):
            raise ValueError(f"trust region covariance shape {self.covariance.shape} does not match mean size {self.mean.size}")
        if not self.max_distance > 0:
            raise ValueError(f"trust region max_distance must be positive, got {self.max_distance}")
        try:
            self._chol = np.linalg.cholesky(self.covariance)
        except np.linalg.LinAlgError:
            raise ValueError("trust region covariance is not positive definite") from None

    def distance(self, weights: np.ndarray) -> float:
        diff = np.asarray(weights, dtype=float) - self.mean
        return float(np.linalg.norm(np.linalg.solve(self._chol, diff)))

    def project(self, weights: np.ndarray) -> tuple[np.ndarray, float, bool]:
        """(weights inside the region, distance before projection, whether it was projected)."""
        weights = np.asarray(weights, dtype=float)
        if not np.all(np.isfinite(weights)):
            return self.mean.copy(), float("inf"), True
        d = self.distance(weights)
        if d <= self.max_distance:
            return weights, d, False
        return self.mean + (weights - self.mean) * (self.max_distance / d), d, True
