"""Rhythmic dynamic movement primitive (Ijspeert et al. 2013, Sec. 2.1.2), the paper's baseline.

    tau dz   = alpha_z (beta_z (g - y) - z) + f(phi)
    tau dy   = z
    tau dphi = 1                       (phi: 0 .. 2 pi over one cycle of period T, tau = T / (2 pi))
    f(phi)   = sum_i psi_i(phi) w_i r / sum_i psi_i(phi)
    psi_i    = exp(h (cos(phi - c_i) - 1)),   c_i = 2 pi i / N

g is the anchor (the cycle mean of the demonstration), r the amplitude (1: the weights carry the
scale). Weights are learnt by locally weighted regression (Ijspeert Eq. 2.14), one weighted
least-squares problem per kernel against the target forcing term

    f_target(t) = tau^2 ddy_demo - alpha_z (beta_z (g - y_demo) - tau dy_demo),
    w_i = sum_t psi_i(t) r f_target(t) / sum_t psi_i(t) r^2 .

Demonstration derivatives are periodic central differences (one cycle, heel strike to heel strike,
so sample E wraps to sample 0). Integration over one cycle starts from the demonstration's
y(0), z(0) = tau dy(0) and uses semi-implicit Euler with `substeps` steps per sample (default 20; why:
docs/decisions.md, "DMP baseline: kernel width and integrator").

The integrated trajectory is affine in the weights (the ODE is linear in f, f is linear in w), so
`linear_response` integrates once for the N unit weight vectors and returns (A, b) with
y = A w + b. Rolling out K candidate weight vectors is then one matmul, exactly equal to K
integrations (tested); this is what PI^2 rollouts use, so the ProMP/DMP timing comparison measures
the optimisers and not a Python ODE loop.

Kernel width h: default 2.5 N (Ijspeert et al. leave it to the user; why: docs/decisions.md,
"DMP baseline: kernel width and integrator"; `hexo-bench paper` reports the best width per N).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * np.pi


def periodic_derivatives(y: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """First and second derivative of one periodic cycle sampled at dt (central differences, wrapped)."""
    yp = np.roll(y, -1, axis=-1)
    ym = np.roll(y, 1, axis=-1)
    return (yp - ym) / (2.0 * dt), (yp - 2.0 * y + ym) / (dt * dt)


@dataclass(frozen=True)
class DMPState:
    """Everything but the weights: anchor g, initial position y0 and initial scaled velocity z0."""

    goal: float
    y0: float
    z0: float


@dataclass(frozen=True)
class RhythmicDMP:
    num_basis: int
    width: float | None = None       # Ijspeert's h; None -> 2.5 * num_basis
    alpha_z: float = 25.0
    beta_z: float = 25.0 / 4.0       # critically damped
    period: float = 1.0              # seconds per cycle (phase units: one cycle = 1)
    substeps: int = 20

    def __post_init__(self):
        if int(self.num_basis) != self.num_basis or self.num_basis < 1:
            raise ValueError(f"num_basis must be a positive integer, got {self.num_basis!r}")
        if self.width is not None and (not np.isfinite(self.width) or self.width <= 0):
            raise ValueError(f"DMP kernel width h must be a finite positive number, got {self.width!r}")
        if self.period <= 0 or self.substeps < 1:
            raise ValueError("period must be > 0 and substeps >= 1")

    @property
    def h(self) -> float:
        return 2.5 * self.num_basis if self.width is None else float(self.width)

    @property
    def tau(self) -> float:
        return self.period / TWO_PI

    @property
    def centers(self) -> np.ndarray:
        return TWO_PI * np.arange(self.num_basis) / self.num_basis

    def kernels(self, phi) -> np.ndarray:
        """psi_i(phi), shape phi.shape + (N,)."""
        return np.exp(self.h * (np.cos(np.asarray(phi, dtype=float)[..., None] - self.centers) - 1.0))

    def forcing_basis(self, phi) -> np.ndarray:
        """g(phi) = psi r / sum psi (r = 1), so f = g . w; also PI^2's basis vector g_t."""
        psi = self.kernels(phi)
        return psi / psi.sum(axis=-1, keepdims=True)

    def sample_phases(self, num_steps: int) -> np.ndarray:
        return TWO_PI * np.arange(num_steps) / num_steps

    # -- learning
    def fit(self, y) -> tuple[np.ndarray, DMPState]:
        """LWR weights (N,) and the start state from one periodic cycle y (E,) sampled uniformly."""
        y = np.asarray(y, dtype=float)
        if y.ndim != 1 or y.size < 3 or not np.all(np.isfinite(y)):
            raise ValueError(f"demonstration must be a finite 1-D cycle of >= 3 samples, got shape {y.shape}")
        e = y.size
        dt = self.period / e
        dy, ddy = periodic_derivatives(y, dt)
        goal = float(y.mean())
        tau = self.tau
        f_target = tau * tau * ddy - self.alpha_z * (self.beta_z * (goal - y) - tau * dy)
        psi = self.kernels(self.sample_phases(e))                 # (E, N), r = 1
        w = (psi.T @ f_target) / psi.sum(axis=0)
        return w, DMPState(goal, float(y[0]), float(tau * dy[0]))

    # -- reproduction
    def integrate(self, weights, state: DMPState, num_steps: int) -> np.ndarray:
        """Integrate one cycle for weights (N,) or (K, N); returns (E,) or (K, E) positions."""
        w = np.asarray(weights, dtype=float)
        single = w.ndim == 1
        w2 = np.atleast_2d(w)
        if w2.shape[-1] != self.num_basis:
            raise ValueError(f"weights must have {self.num_basis} columns, got shape {w.shape}")
        out = self._integrate_columns(w2.T, np.full(w2.shape[0], state.goal),
                                      np.full(w2.shape[0], state.y0), np.full(w2.shape[0], state.z0), num_steps)
        return out[:, 0] if single else out.T

    def _integrate_columns(self, w_cols, goal, y0, z0, num_steps):
        """Vectorised over columns: w_cols (N, C), goal/y0/z0 (C,) -> y (E, C)."""
        sub = self.substeps
        dt = self.period / (num_steps * sub)
        tau = self.tau
        phases = TWO_PI * np.arange(num_steps * sub) / (num_steps * sub)
        forcing = self.forcing_basis(phases) @ w_cols               # (E*sub, C)
        y = np.array(y0, dtype=float)
        z = np.array(z0, dtype=float)
        out = np.empty((num_steps,) + y.shape)
        a, b = self.alpha_z, self.beta_z
        k = dt / tau
        for i in range(num_steps * sub):
            if i % sub == 0:
                out[i // sub] = y
            z = z + k * (a * (b * (goal - y) - z) + forcing[i])
            y = y + k * z
        return out

    def linear_response(self, state: DMPState, num_steps: int) -> tuple[np.ndarray, np.ndarray]:
        """(A (E, N), b (E,)) with integrate(w) == A @ w + b exactly (up to round-off)."""
        n = self.num_basis
        cols = np.concatenate([np.eye(n), np.zeros((n, 1))], axis=1)         # unit weights + zero weights
        c = n + 1
        y = self._integrate_columns(cols, np.full(c, state.goal), np.full(c, state.y0),
                                    np.full(c, state.z0), num_steps)
        b = y[:, -1].copy()
        return y[:, :n] - b[:, None], b
