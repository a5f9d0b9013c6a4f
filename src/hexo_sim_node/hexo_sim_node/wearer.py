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
from hexo_common.joints import LEGS

from .gait_clock import PERTURB_HARMONICS, REFERENCE_FROUDE_SPEED, GaitClock, Stride, froude_speed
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


_N_HARM = max(NORMATIVE_HIP.order, NORMATIVE_KNEE.order, SIGNATURE_HARMONICS, PERTURB_HARMONICS)
_W = [TWO_PI * k for k in range(1, _N_HARM + 1)]
_HIP_A, _HIP_B = [float(x) for x in NORMATIVE_HIP.a], [float(x) for x in NORMATIVE_HIP.b]
_KNEE_A, _KNEE_B = [float(x) for x in NORMATIVE_KNEE.a], [float(x) for x in NORMATIVE_KNEE.b]


def _series(cos_k, sin_k, a, b) -> tuple[float, float]:
    """(sum a_k cos + b_k sin, its d/dw) over len(a) harmonics (no constant term)."""
    v = d = 0.0
    for k in range(len(a)):
        c, s, ak, bk = cos_k[k], sin_k[k], a[k], b[k]
        v += ak * c + bk * s
        d += _W[k] * (bk * c - ak * s)
    return v, d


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
        self._signature_lists = tuple([float(x) for x in sig] for sig in self._signature)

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
        out = self._param_cache[key] = [float(x) for x in np.concatenate([
            [p.hip_gain * g_h * pert[0], p.knee_gain * g_k * pert[1], pert[2], pert[3], p.knee_loading_gain * g_lr],
            pert[4:4 + 2 * h], pert[4 + 2 * h:4 + 4 * h]])]
        return out

    def joint_angles(self, leg: str, t: float) -> tuple[float, float, float, float, Stride, float, float]:
        """(hip, knee, hip rate, knee rate, stride, z, z rate) of one leg at time t.

        Plain-float arithmetic on purpose: the simulator calls this 1,000 times per simulated
        second per leg, and for 3-7 harmonics numpy's per-call overhead costs more than the maths.
        """
        p = self.profile
        stride, nxt = self.clock.stride_at(leg, t)
        zdot = 1.0 / stride.duration
        z = (t - stride.t_heel_strike) * zdot
        a, b = self._stride_params(stride), self._stride_params(nxt)
        bl, dbl = _smoothstep(z)
        q = [x + (y - x) * bl for x, y in zip(a, b)]   # blended parameters
        dq = [(y - x) * dbl for x, y in zip(a, b)]     # d q / dz
        w, dw = smooth_phase_warp(z, stride.stance_fraction)
        # cos/sin of harmonics 1..K from one complex exponential, shared by the normative
        # curves (order K), the signature (first 4) and the per-stride perturbation (first 3).
        e1 = complex(math.cos(TWO_PI * w), math.sin(TWO_PI * w))
        e, cos_k, sin_k = e1, [], []
        for _ in range(_N_HARM):
            cos_k.append(e.real)
            sin_k.append(e.imag)
            e *= e1
        h, ns = PERTURB_HARMONICS, SIGNATURE_HARMONICS
        sig_h, sig_k = self._signature_lists

        # hip
        n_h, dn_h = _series(cos_k, sin_k, _HIP_A, _HIP_B)
        s_h, ds_h = _series(cos_k, sin_k, sig_h[:ns], sig_h[ns:])
        p_h, dp_h = _series(cos_k, sin_k, q[5:5 + h], q[5 + h:5 + 2 * h])
        pz_h, _ = _series(cos_k, sin_k, dq[5:5 + h], dq[5 + h:5 + 2 * h])
        dev_h = n_h + NORMATIVE_HIP.a0 - _HIP_MEAN + s_h + p_h
        ddev_h = (dn_h + ds_h + dp_h) * dw + pz_h
        hip = _HIP_MEAN + p.hip_offset_rad + q[2] + q[0] * dev_h
        dhip = dq[2] + dq[0] * dev_h + q[0] * ddev_h

        # knee
        n_k, dn_k = _series(cos_k, sin_k, _KNEE_A, _KNEE_B)
        s_k, ds_k = _series(cos_k, sin_k, sig_k[:ns], sig_k[ns:])
        p_k, dp_k = _series(cos_k, sin_k, q[5 + 2 * h:5 + 3 * h], q[5 + 3 * h:5 + 4 * h])
        pz_k, _ = _series(cos_k, sin_k, dq[5 + 2 * h:5 + 3 * h], dq[5 + 3 * h:5 + 4 * h])
        dev_k = n_k + NORMATIVE_KNEE.a0 - _KNEE_MIN + s_k + p_k
        ddev_k = (dn_k + ds_k + dp_k) * dw + pz_k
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
        for k, leg in enumerate(LEGS):
            hip, knee, dhip, dknee, s, z, zdot = self.joint_angles(leg, t)
            pos[2 * k], pos[2 * k + 1] = hip, knee
            vel[2 * k], vel[2 * k + 1] = dhip, dknee
            phase[k], rate[k] = z, zdot
            stance[k] = t < s.t_toe_off
            idx[k], hs[k], to[k], dur[k], sf[k] = s.index, s.t_heel_strike, s.t_toe_off, s.duration, s.stance_fraction
        return WearerState(t=t, position=pos, velocity=vel, phase=phase, phase_rate=rate, in_stance=stance,
                           stride_index=idx, heel_strike_time=hs, toe_off_time=to, stride_duration=dur,
                           stance_fraction=sf, speed=self.profile.speed_at(t), cadence=float(120.0 / dur.mean()))
