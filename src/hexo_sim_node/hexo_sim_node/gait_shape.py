"""Normative sagittal hip and knee flexion over one gait cycle, as truncated Fourier series.

The default wearer walks like a normative adult. Rather than hard-coding opaque Fourier
coefficients, the shape is written down as the landmark values textbooks report for level walking
at a comfortable speed (Winter 1991, "The Biomechanics and Motor Control of Human Gait";
Perry & Burnfield 2010, "Gait Analysis") and a smooth periodic curve is fitted through them:
a penalised least-squares Fourier series (the penalty on k^4 * |c_k|^2 is the discrete analogue of
a smoothing spline's curvature penalty, so sparse landmarks do not make the series ring).

Phase z in [0, 1): 0 = heel strike of that leg, toe-off at ``NORMATIVE_TOE_OFF`` (60 %).
Angles in rad, flexion positive, knee 0 = straight (the conventions of the real data README).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * math.pi

#: Toe-off phase of the normative landmark curves below (stance = 60 % of the cycle).
NORMATIVE_TOE_OFF = 0.60

# (phase, angle in degrees). Hip: ~26 deg flexion at heel strike, extending through stance to
# ~-11 deg near 50 %, flexing through swing to a ~30 deg peak near 85 %, slight retraction
# before the next strike. Knee: ~5 deg at heel strike, ~18 deg loading-response peak at ~15 %,
# ~5 deg in mid/terminal stance, ~38 deg at toe-off, ~63 deg swing peak at ~72 %, ~3 deg just
# before heel strike.
NORMATIVE_HIP_DEG = (
    (0.00, 26.0), (0.05, 25.0), (0.10, 22.0), (0.20, 13.0), (0.30, 4.0), (0.40, -5.0),
    (0.50, -11.0), (0.55, -9.0), (0.60, -2.0), (0.65, 7.0), (0.70, 16.0), (0.75, 23.0),
    (0.80, 28.0), (0.85, 30.0), (0.90, 29.5), (0.95, 27.5),
)
NORMATIVE_KNEE_DEG = (
    (0.00, 5.0), (0.05, 11.0), (0.10, 16.5), (0.15, 18.0), (0.20, 16.0), (0.30, 9.0),
    (0.40, 5.5), (0.45, 7.0), (0.50, 13.0), (0.55, 24.0), (0.60, 38.0), (0.65, 52.0),
    (0.70, 61.0), (0.73, 63.0), (0.78, 58.0), (0.85, 40.0), (0.90, 22.0), (0.95, 7.0),
)


@dataclass(frozen=True)
class FourierCurve:
    """theta(z) = a0 + sum_k a_k cos(2 pi k z) + b_k sin(2 pi k z), periodic in z with period 1."""

    a0: float
    a: np.ndarray  # shape (K,), cos coefficients of harmonics 1..K
    b: np.ndarray  # shape (K,), sin coefficients of harmonics 1..K

    @property
    def order(self) -> int:
        return int(self.a.shape[0])

    def value(self, z):
        """Curve value at phase(s) z (rad)."""
        z = np.asarray(z, dtype=float)
        k = np.arange(1, self.order + 1)
        arg = TWO_PI * np.multiply.outer(z, k)
        return self.a0 + np.cos(arg) @ self.a + np.sin(arg) @ self.b

    def derivative(self, z):
        """d theta / dz at phase(s) z (rad per cycle)."""
        z = np.asarray(z, dtype=float)
        k = np.arange(1, self.order + 1)
        arg = TWO_PI * np.multiply.outer(z, k)
        w = TWO_PI * k
        return np.cos(arg) @ (w * self.b) - np.sin(arg) @ (w * self.a)

    def value_and_derivative(self, z: float) -> tuple[float, float]:
        """Scalar fast path (the simulator evaluates 4 joints every millisecond)."""
        k = self._k
        arg = TWO_PI * z * k
        c, s = np.cos(arg), np.sin(arg)
        return (self.a0 + float(c @ self.a + s @ self.b),
                float(c @ (TWO_PI * k * self.b) - s @ (TWO_PI * k * self.a)))

    @property
    def _k(self) -> np.ndarray:
        return np.arange(1.0, self.order + 1.0)

    @property
    def mean(self) -> float:
        return float(self.a0)


def fit_periodic_fourier(phases, values, order: int = 8, smoothing: float = 1e-6) -> FourierCurve:
    """Penalised least-squares Fourier fit of periodic samples (phase in [0,1), any spacing).

    Minimises sum (theta(z_i) - y_i)^2 + smoothing * sum_k k^4 (a_k^2 + b_k^2).
    """
    z = np.asarray(phases, dtype=float).ravel()
    y = np.asarray(values, dtype=float).ravel()
    if z.shape != y.shape or z.size < 3:
        raise ValueError(f"need matching phase/value arrays with >= 3 points, got {z.size} and {y.size}")
    if order < 1:
        raise ValueError(f"order must be >= 1, got {order}")
    k = np.arange(1, order + 1)
    arg = TWO_PI * np.multiply.outer(z, k)
    design = np.hstack([np.ones((z.size, 1)), np.cos(arg), np.sin(arg)])
    penalty = np.concatenate([[0.0], k ** 4.0, k ** 4.0]) * smoothing
    coef = np.linalg.solve(design.T @ design + np.diag(penalty), design.T @ y)
    return FourierCurve(a0=float(coef[0]), a=coef[1:order + 1].copy(), b=coef[order + 1:].copy())


def _from_degrees(landmarks) -> FourierCurve:
    arr = np.asarray(landmarks, dtype=float)
    return fit_periodic_fourier(arr[:, 0], np.deg2rad(arr[:, 1]), order=7, smoothing=3e-4)


#: Default hip and knee flexion curves (rad) of a normative adult at comfortable speed.
NORMATIVE_HIP = _from_degrees(NORMATIVE_HIP_DEG)
NORMATIVE_KNEE = _from_degrees(NORMATIVE_KNEE_DEG)

#: Phase of the knee loading-response flexion peak (its amplitude is the most speed-dependent
#: feature of the knee curve, see wearer.py).
KNEE_LOADING_PEAK_PHASE = 0.15


def loading_bump(z: float, width: float = 0.06) -> tuple[float, float]:
    """Unit periodic bump centred on the knee loading-response peak, and its d/dz.

    A von Mises shape exp(kappa (cos(2 pi (z - c)) - 1)) with kappa chosen so the bump's
    standard deviation is ``width`` (kappa ~ 1 / (2 pi width)^2).
    """
    kappa = 1.0 / (TWO_PI * width) ** 2
    d = TWO_PI * (z - KNEE_LOADING_PEAK_PHASE)
    v = math.exp(kappa * (math.cos(d) - 1.0))
    return v, -v * kappa * math.sin(d) * TWO_PI


def smooth_phase_warp(z: float, stance_fraction: float) -> tuple[float, float]:
    """Monotone periodic warp w(z) with w(0)=0, w(1)=1, w'(0)=w'(1)=1, w(s)=NORMATIVE_TOE_OFF.

    w(z) = z + c (sin(2 pi z) - sin(4 pi z) / 2) / (2 pi) keeps phase 0 at heel strike and moves
    the normative toe-off landmark to this stride's toe-off s. Its slope is 1 at heel strike
    whatever c is, so strides with different stance fractions join without a velocity jump.
    w' = 1 + c (cos 2 pi z - cos 4 pi z) stays > 0 for -0.88 < c < 0.5 (stance fractions of
    about 0.55-0.70); outside that c is clipped and toe-off lands slightly off the landmark.
    Returns (w, dw/dz).
    """
    s = stance_fraction
    g = math.sin(TWO_PI * s) - 0.5 * math.sin(2.0 * TWO_PI * s)
    c = TWO_PI * (NORMATIVE_TOE_OFF - s) / g if abs(g) > 1e-9 else 0.0
    c = max(-0.85, min(0.48, c))
    a = TWO_PI * z
    return (z + c * (math.sin(a) - 0.5 * math.sin(2.0 * a)) / TWO_PI,
            1.0 + c * (math.cos(a) - math.cos(2.0 * a)))
