"""Rhythmic (von Mises) basis functions over the gait phase z in [0, 1) (paper Eq. 5-6).

    b_i(z)   = exp(cos(2 pi (z - c_i)) / h),   c_i = i / N,  i = 0..N-1
    phi_i(z) = b_i(z) / sum_j b_j(z)

and the analytic phase derivative, so velocities are dPhi/dz * dz/dt (the phase rate):

    g_i(z)      = d log b_i / dz = -2 pi sin(2 pi (z - c_i)) / h
    dphi_i / dz = phi_i (g_i - sum_j phi_j g_j)

The exponent is shifted by its maximum before exp(): normalisation cancels the shift, so any
width h > 0 (including the very narrow ones) is finite. Everything is periodic in z with period 1,
in value and derivative.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class VonMisesBasis:
    """N normalised von Mises bumps with centres i/N and width h (paper convention, Eq. 5)."""

    num_basis: int
    width: float

    def __post_init__(self):
        if int(self.num_basis) != self.num_basis or self.num_basis < 1:
            raise ValueError(f"num_basis must be a positive integer, got {self.num_basis!r}")
        if not np.isfinite(self.width) or self.width <= 0.0:
            raise ValueError(f"basis width h must be a finite positive number, got {self.width!r}")

    @property
    def centers(self) -> np.ndarray:
        return np.arange(self.num_basis) / self.num_basis

    def _unnormalised_log(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        angle = TWO_PI * (np.asarray(z, dtype=float)[..., None] - self.centers)
        return np.cos(angle) / self.width, angle

    def __call__(self, z) -> np.ndarray:
        """Phi(z): shape z.shape + (N,), rows sum to 1."""
        return self.values(z)

    def values(self, z) -> np.ndarray:
        logb, _ = self._unnormalised_log(z)
        b = np.exp(logb - logb.max(axis=-1, keepdims=True))
        return b / b.sum(axis=-1, keepdims=True)

    def values_and_derivatives(self, z) -> tuple[np.ndarray, np.ndarray]:
        """(Phi(z), dPhi/dz(z)), each of shape z.shape + (N,). Derivative rows sum to 0."""
        logb, angle = self._unnormalised_log(z)
        b = np.exp(logb - logb.max(axis=-1, keepdims=True))
        phi = b / b.sum(axis=-1, keepdims=True)
        g = -TWO_PI * np.sin(angle) / self.width
        dphi = phi * (g - np.sum(phi * g, axis=-1, keepdims=True))
        return phi, dphi

    def derivatives(self, z) -> np.ndarray:
        return self.values_and_derivatives(z)[1]
