"""When each foot strikes and leaves the ground: the virtual wearer's step timeline.

Walking is generated as one alternating sequence of heel strikes (L, R, L, R, ...), one step at
a time, each step's duration drawn from the walking speed at that moment and the subject's
variability. A leg's stride runs from its heel strike to its next one (two steps), so

* the legs are half a cycle apart on average, and the offset varies exactly as much as real
  step durations do (no drift, no separate per-leg clocks to keep in sync);
* a speed change acts on the next step, the way a treadmill belt change reaches the wearer;
* the phase of a leg is linear in time within each stride (0 at heel strike, 1 at the next),
  and its rate changes only at heel strikes, like the phase estimate of the gait-phase node.

Everything random is drawn in step order from one generator, so a given seed gives the same
walk whatever times are queried and in which order.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np
from hexo_common.joints import LEGS

from .subjects import SubjectProfile

GRAVITY = 9.80665

#: Dimensionless speed v / sqrt(g L) of the normative landmark curves (1.2 m/s for L = 0.93 m).
REFERENCE_FROUDE_SPEED = 0.40
#: Stride length / leg length = STRIDE_COEF * (v / sqrt(g L)) ** STRIDE_EXP. Dimensionless
#: walking relation (Alexander's dynamic similarity); the two constants put a 1.75 m adult at
#: ~1.08 s strides at 1.3 m/s and ~1.25 s at 0.9 m/s, as in normative cadence tables.
STRIDE_COEF = 2.49
STRIDE_EXP = 0.6
#: Stance fraction at the reference speed and its slope per unit of dimensionless speed
#: (about 63 % at slow, 60 % at comfortable and 58 % at fast walking).
STANCE_AT_REFERENCE = 0.60
STANCE_SLOPE = -0.15
#: Number of shape-perturbation harmonics per joint (see wearer.py).
PERTURB_HARMONICS = 3


def froude_speed(speed: float, leg_length: float) -> float:
    return speed / math.sqrt(GRAVITY * leg_length)


def nominal_stride_time(profile: SubjectProfile, speed: float) -> float:
    """Stride duration (s) of this subject at this speed, from dynamic similarity."""
    leg = profile.leg_length_m
    stride_len = leg * STRIDE_COEF * froude_speed(speed, leg) ** STRIDE_EXP
    return stride_len / speed / profile.cadence_scale


def nominal_stance_fraction(profile: SubjectProfile, speed: float) -> float:
    fr = froude_speed(speed, profile.leg_length_m)
    return STANCE_AT_REFERENCE + STANCE_SLOPE * (fr - REFERENCE_FROUDE_SPEED) + profile.stance_offset


@dataclass(frozen=True)
class Stride:
    """One leg's gait cycle: heel strike -> toe-off -> next heel strike."""

    leg: str              # "left" | "right"
    index: int            # stride number of this leg (0 = first stride that starts in the walk)
    t_heel_strike: float  # s
    t_toe_off: float      # s
    t_end: float          # s, next heel strike of the same leg
    speed: float          # m/s, walking speed when the stride started
    irregular: bool       # drawn as an irregular (unstable) step
    #: Per-stride perturbation: [hip gain, knee gain, hip offset (rad), knee offset (rad),
    #: hip harmonics a1..aH b1..bH, knee harmonics a1..aH b1..bH] (rad).
    perturbation: np.ndarray

    @property
    def duration(self) -> float:
        return self.t_end - self.t_heel_strike

    @property
    def stance_fraction(self) -> float:
        return (self.t_toe_off - self.t_heel_strike) / self.duration


class GaitClock:
    """Lazily generated heel-strike timeline of both legs (see module docstring)."""

    def __init__(self, profile: SubjectProfile, rng: np.random.Generator, t_start: float = 0.0):
        self.profile = profile
        self._rng = rng
        # The subject is already walking at t_start: the first heel strikes lie well before it,
        # so every leg has a complete earlier stride (and toe-off) at any t >= t_start.
        t0 = t_start - nominal_stride_time(profile, profile.speed_at(t_start)) * 3.0
        self._step_times: list[float] = [t0]
        self._step_irregular: list[bool] = [False]
        self._strides: dict[str, list[Stride]] = {leg: [] for leg in LEGS}
        self._starts: dict[str, list[float]] = {leg: [] for leg in LEGS}
        self._extend(t_start + 5.0)

    # -- generation --------------------------------------------------------------------------
    def _next_step_duration(self, t: float, leg: str) -> tuple[float, bool]:
        p, rng = self.profile, self._rng
        nominal = 0.5 * nominal_stride_time(p, p.speed_at(t))
        sign = 1.0 if leg == "left" else -1.0
        factor = (1.0 + sign * 0.5 * p.step_asymmetry) * (1.0 + p.stride_time_cv * rng.standard_normal())
        irregular = bool(rng.random() < p.irregular_step_prob)
        if irregular:
            factor *= rng.uniform(0.75, 1.35)
        return nominal * min(2.0, max(0.5, factor)), irregular

    def _perturbation(self, irregular: bool) -> np.ndarray:
        p, rng = self.profile, self._rng
        scale = 3.0 if irregular else 1.0
        gains = 1.0 + scale * p.amplitude_cv * rng.standard_normal(2)
        offsets = scale * p.shape_noise_rad * rng.standard_normal(2)
        # a cos + b sin over H harmonics with a, b ~ N(0, s^2) has RMS s sqrt(H): divide it out.
        harm = scale * p.shape_noise_rad / math.sqrt(PERTURB_HARMONICS) * rng.standard_normal(4 * PERTURB_HARMONICS)
        return np.concatenate([gains, offsets, harm])

    def _extend(self, t_until: float) -> None:
        """Generate steps until both legs have two complete strides beyond t_until."""
        rng = self._rng
        while any(len(self._strides[leg]) < 2 or self._strides[leg][-2].t_heel_strike <= t_until
                  for leg in LEGS):
            i = len(self._step_times) - 1  # index of the last generated heel strike
            leg = LEGS[i % 2]               # step i is a left strike when i is even
            dur, irregular = self._next_step_duration(self._step_times[i], leg)
            self._step_times.append(self._step_times[i] + dur)
            self._step_irregular.append(irregular)
            if i >= 1:
                # Step i+1 closes the stride of the leg that struck at step i-1.
                j = i - 1
                self._close_stride(j, LEGS[j % 2], rng)

    def _close_stride(self, j: int, leg: str, rng: np.random.Generator) -> None:
        p = self.profile
        t_hs, t_next_other, t_end = self._step_times[j], self._step_times[j + 1], self._step_times[j + 2]
        speed = p.speed_at(t_hs)
        irregular = self._step_irregular[j] or self._step_irregular[j + 1]
        # Stance fraction varies with the same relative spread as step durations.
        s = nominal_stance_fraction(p, speed) + (0.5 * p.stride_time_cv * (3.0 if irregular else 1.0)) * rng.standard_normal()
        duration = t_end - t_hs
        # Walking always has double support: the toe leaves after the other heel lands.
        s_min = (t_next_other - t_hs) / duration + 0.04
        s = min(0.75, max(s, s_min, 0.5))
        pert = self._perturbation(irregular)
        strides = self._strides[leg]
        strides.append(Stride(leg=leg, index=len(strides), t_heel_strike=t_hs, t_toe_off=t_hs + s * duration,
                              t_end=t_end, speed=speed, irregular=irregular, perturbation=pert))
        self._starts[leg].append(t_hs)

    # -- queries -----------------------------------------------------------------------------
    def stride_at(self, leg: str, t: float) -> tuple[Stride, Stride]:
        """The stride of `leg` containing time t, and the one after it."""
        self._extend(t)
        k = bisect.bisect_right(self._starts[leg], t) - 1
        if k < 0:
            raise ValueError(f"t={t:.3f} s is before the first generated {leg} heel strike "
                             f"({self._starts[leg][0]:.3f} s)")
        strides = self._strides[leg]
        return strides[k], strides[k + 1]

    def phase(self, leg: str, t: float) -> tuple[float, float]:
        """(phase in [0, 1), phase rate in 1/s) of `leg` at time t."""
        s, _ = self.stride_at(leg, t)
        return (t - s.t_heel_strike) / s.duration, 1.0 / s.duration

    def strides_between(self, leg: str, t0: float, t1: float) -> list[Stride]:
        """Strides of `leg` whose heel strike lies in [t0, t1)."""
        self._extend(t1)
        starts = self._starts[leg]
        lo, hi = bisect.bisect_left(starts, t0), bisect.bisect_left(starts, t1)
        return self._strides[leg][lo:hi]

    def events_between(self, t0: float, t1: float) -> list[tuple[float, str, str]]:
        """True gait events in [t0, t1), sorted: (time, leg, 'heel_strike' | 'toe_off'), leg "left" | "right"."""
        self._extend(t1)
        out = []
        for leg in LEGS:
            strides = self._strides[leg]
            k = max(0, bisect.bisect_right(self._starts[leg], t0) - 2)
            for s in strides[k:]:
                if s.t_heel_strike >= t1:
                    break
                if t0 <= s.t_heel_strike < t1:
                    out.append((s.t_heel_strike, leg, "heel_strike"))
                if t0 <= s.t_toe_off < t1:
                    out.append((s.t_toe_off, leg, "toe_off"))
        out.sort()
        return out

    def last_step_before(self, t: float) -> tuple[float, float]:
        """(time of the last heel strike of either foot <= t, duration of that step)."""
        self._extend(t)
        i = bisect.bisect_right(self._step_times, t) - 1
        return self._step_times[i], self._step_times[i + 1] - self._step_times[i]
