"""The virtual wearer: true hip and knee flexion of both legs over time, from a subject profile.

Per leg and stride, with phase z (0 at heel strike) and w = warp(z) moving the normative toe-off
to this stride's stance fraction (gait_shape.smooth_phase_warp):

    hip(z)  = m_h + o_h + G_h * (N_h(w) - m_h + D_h(w))
    knee(z) = k_0 + o_k + G_k * (N_k(w) - k_0 + D_k(w)) + (g_lr - 1) * A_lr * bump(w)

N = normative curve, m_h its mean, k_0 its minimum (the knee is scaled about the near-straight
knee, so a smaller range never bends it backwards); D = the subject's fixed signature plus this
stride's perturbation (harmonics); G = subject gain x speed gain x per-stride gain; o = offsets;
A_lr = 0.2 rad loading-response bump scaled by g_lr. Per-stride quantities blend smoothly
(smoothstep over the stride) into the next stride's, so angle and velocity stay continuous.

Speed dependence, in dimensionless speed v / sqrt(g L) relative to 0.40 (Lelas et al. 2003 and
Winter 1991: hip range grows ~25 % from slow to fast walking, the knee loading-response flexion
roughly doubles, the swing peak changes little): hip gain slope 0.8, loading slope 2.5, knee
swing slope 0.3 per unit. Body size enters through the leg length (cadence and dimensionless
speed), body weight through the shoe forces.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .gait_clock import LEFT, RIGHT, PERTURB_HARMONICS, REFERENCE_FROUDE_SPEED, GaitClock, Stride, froude_speed
from .gait_shape import NORMATIVE_HIP, NORMATIVE_KNEE, TWO_PI, loading_bump, smooth_phase_warp
from .subjects import SubjectProfile

#: Joint order used everywhere in the simulator (matches the DBC's LH, LK, RH, RK and the
#: EXO_FAULT joint enumeration 0..3).
JOINTS = ("left_hip", "left_knee", "right_hip", "right_knee")

HIP_SPEED_SLOPE = 0.8
KNEE_SWING_SPEED_SLOPE = 0.3
KNEE_LOADING_SPEED_SLOPE = 2.5
KNEE_LOADING_AMPLITUDE = 0.2  # rad
SIGNATURE_HARMONICS = 4

_HIP_MEAN = NORMATIVE_HIP.mean
_KNEE_MIN = float(NORMATIVE_KNEE.value(np.linspace(0.0, 1.0, 1001)).min())


#: The knee cannot hyperextend: perturbed curves are bent smoothly onto this floor (rad).
KNEE_FLOOR = 0.0
_FLOOR_SOFTNESS = 0.015


def _soft_floor(x: float, dx: float) -> tuple[float, float]:
    """floor + softness * log(1 + exp((x - floor) / softness)): identity above ~4 softness."""
    u = (x - KNEE_FLOOR) / _FLOOR_SOFTNESS
    if u > 30.0:
        return x, dx
    return KNEE_FLOOR + _FLOOR_SOFTNESS * math.log1p(math.exp(u)), dx / (1.0 + math.exp(-u))


def _smoothstep(z: float) -> tuple[float, float]:
    return z * z * (3.0 - 2.0 * z), 6.0 * z * (1.0 - z)


_K = np.arange(1.0, max(NORMATIVE_HIP.order, NORMATIVE_KNEE.order, SIGNATURE_HARMONICS, PERTURB_HARMONICS) + 1.0)
_W = TWO_PI * _K


def _curve(curve, cos_k: np.ndarray, sin_k: np.ndarray) -> tuple[float, float]:
    """(value, d/dw) of a FourierCurve from precomputed cos/sin of its harmonics."""
    n = curve.order
    c, s = cos_k[:n], sin_k[:n]
    return (curve.a0 + float(c @ curve.a + s @ curve.b),
            float(c @ (_W[:n] * curve.b) - s @ (_W[:n] * curve.a)))


@dataclass
class WearerState:
    """True state of the wearer at time t (arrays in JOINTS order or per leg [left, right])."""

    t: float
    position: np.ndarray        # (4,) rad
    velocity: np.ndarray        # (4,) rad/s
    phase: np.ndarray           # (2,) in [0, 1), 0 = heel strike of that leg
    phase_rate: np.ndarray      # (2,) 1/s
    in_stance: np.ndarray       # (2,) bool
    stride_index: np.ndarray    # (2,) int
    heel_strike_time: np.ndarray  # (2,) s, start of the current stride
    toe_off_time: np.ndarray    # (2,) s, toe-off of the current stride (may be in the future)
    stride_duration: np.ndarray  # (2,) s
    stance_fraction: np.ndarray  # (2,)
    speed: float                # m/s, walking speed now
    cadence: float              # steps/min, from the current strides


class VirtualWearer:
    """A subject walking: ``state(t)`` gives the true joint angles, phases and events."""

    def __init__(self, profile: SubjectProfile, seed: int = 0, t_start: float = 0.0):
        self.profile = profile
        self.clock = GaitClock(profile, np.random.default_rng(seed), t_start=t_start)
        sig_rng = np.random.default_rng([profile.signature_seed, 0x5E0])
        # a cos + b sin over H harmonics with a, b ~ N(0, s^2) has RMS s sqrt(H).
        sig_sd = profile.signature_rad / math.sqrt(SIGNATURE_HARMONICS)
        self._signature = (sig_sd * sig_rng.standard_normal(2 * SIGNATURE_HARMONICS),
                           sig_sd * sig_rng.standard_normal(2 * SIGNATURE_HARMONICS))
        self._param_cache: dict = {}

    # -- speed-dependent gains ----------------------------------------------------------------
    def _speed_gains(self, speed: float) -> tuple[float, float, float]:
        d = froude_speed(speed, self.profile.leg_length_m) - REFERENCE_FROUDE_SPEED
        return (max(0.3, 1.0 + HIP_SPEED_SLOPE * d), max(0.3, 1.0 + KNEE_SWING_SPEED_SLOPE * d),
                max(0.1, 1.0 + KNEE_LOADING_SPEED_SLOPE * d))

    def _stride_params(self, s: Stride) -> np.ndarray:
        """Everything that is constant within a stride and blends into the next one (cached)."""
        key = (s.leg, s.index)
        cached = self._param_cache.get(key)
        if cached is not None:
            return cached
        if len(self._param_cache) > 64:
            self._param_cache.clear()
        p = self.profile
        g_h, g_k, g_lr = self._speed_gains(s.speed)
        pert = s.perturbation
        h = PERTURB_HARMONICS
        out = self._param_cache[key] = np.concatenate([
            [p.hip_gain * g_h * pert[0], p.knee_gain * g_k * pert[1], pert[2], pert[3], p.knee_loading_gain * g_lr],
            pert[4:4 + 2 * h], pert[4 + 2 * h:4 + 4 * h]])
        return out

    def joint_angles(self, leg: int, t: float) -> tuple[float, float, float, float, Stride, float, float]:
        """(hip, knee, hip rate, knee rate, stride, z, z rate) of one leg at time t."""
        p = self.profile
        stride, nxt = self.clock.stride_at(leg, t)
        zdot = 1.0 / stride.duration
        z = (t - stride.t_heel_strike) * zdot
        a, b = self._stride_params(stride), self._stride_params(nxt)
        bl, dbl = _smoothstep(z)
        q = a + (b - a) * bl          # blended parameters
        dq = (b - a) * dbl            # d q / dz
        w, dw = smooth_phase_warp(z, stride.stance_fraction)
        h = PERTURB_HARMONICS
        # One cos/sin evaluation of harmonics 1..K serves the normative curves (order K), the
        # signature (first 4) and the per-stride perturbation (first 3).
        arg = TWO_PI * w * _K
        cos_k, sin_k = np.cos(arg), np.sin(arg)
        hb = np.concatenate([cos_k[:h], sin_k[:h]])
        dhb = np.concatenate([-sin_k[:h] * _W[:h], cos_k[:h] * _W[:h]])
        ns = SIGNATURE_HARMONICS
        sb = np.concatenate([cos_k[:ns], sin_k[:ns]])
        dsb = np.concatenate([-sin_k[:ns] * _W[:ns], cos_k[:ns] * _W[:ns]])
        sig_h, sig_k = self._signature

        # hip
        n_h, dn_h = _curve(NORMATIVE_HIP, cos_k, sin_k)
        dev_h = n_h - _HIP_MEAN + sig_h @ sb + q[5:5 + 2 * h] @ hb
        ddev_h = (dn_h + sig_h @ dsb + q[5:5 + 2 * h] @ dhb) * dw + dq[5:5 + 2 * h] @ hb
        hip = _HIP_MEAN + p.hip_offset_rad + q[2] + q[0] * dev_h
        dhip = dq[2] + dq[0] * dev_h + q[0] * ddev_h

        # knee
        n_k, dn_k = _curve(NORMATIVE_KNEE, cos_k, sin_k)
        dev_k = n_k - _KNEE_MIN + sig_k @ sb + q[5 + 2 * h:] @ hb
        ddev_k = (dn_k + sig_k @ dsb + q[5 + 2 * h:] @ dhb) * dw + dq[5 + 2 * h:] @ hb
        bump, dbump = loading_bump(w)
        lr = (q[4] - 1.0) * KNEE_LOADING_AMPLITUDE
        knee = _KNEE_MIN + p.knee_offset_rad + q[3] + q[1] * dev_k + lr * bump
        dknee = dq[3] + dq[1] * dev_k + q[1] * ddev_k + lr * dbump * dw + dq[4] * KNEE_LOADING_AMPLITUDE * bump
        knee, dknee = _soft_floor(knee, dknee)
        return hip, knee, dhip * zdot, dknee * zdot, stride, z, zdot

    def state(self, t: float) -> WearerState:
        pos, vel = np.empty(4), np.empty(4)
        phase, rate = np.empty(2), np.empty(2)
        stance, idx = np.zeros(2, bool), np.zeros(2, int)
        hs, to, dur, sf = np.empty(2), np.empty(2), np.empty(2), np.empty(2)
        for leg in (LEFT, RIGHT):
            hip, knee, dhip, dknee, s, z, zdot = self.joint_angles(leg, t)
            pos[2 * leg], pos[2 * leg + 1] = hip, knee
            vel[2 * leg], vel[2 * leg + 1] = dhip, dknee
            phase[leg], rate[leg] = z, zdot
            stance[leg] = t < s.t_toe_off
            idx[leg], hs[leg], to[leg], dur[leg], sf[leg] = s.index, s.t_heel_strike, s.t_toe_off, s.duration, s.stance_fraction
        return WearerState(t=t, position=pos, velocity=vel, phase=phase, phase_rate=rate, in_stance=stance,
                           stride_index=idx, heel_strike_time=hs, toe_off_time=to, stride_duration=dur,
                           stance_fraction=sf, speed=self.profile.speed_at(t), cadence=float(120.0 / dur.mean()))
