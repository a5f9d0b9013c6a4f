"""The trust region of adapted ProMP weights (the motion envelope of the commanded positions
themselves is hexo_common.envelope, with the joint limits of hexo_common.joint_limits).

* TrustRegion: adapted ProMP weights may move at most `max_distance` (Mahalanobis, in units of the
  offline-learned weight distribution) from the learned mean. Further out, they are pulled back
  radially onto the boundary (one solve with the cached Cholesky factor).
  Why: docs/decisions.md, "Trust region of adapted weights".
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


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
