"""Sensing-shoe forces (heel and forefoot normal force per foot) consistent with the gait timeline.

Derived from the same GaitClock as the joint angles, so a heel strike in the shoe data IS the
phase-0 instant of that leg's joint curves and toe-off IS its stance fraction:

* total vertical load = body mass x (g + vertical acceleration of the centre of mass) (the IMU
  model's a_z), shared between the feet: during double support the load moves from the trailing
  to the leading foot as share = 1 - (1 - x)^2, x = time since the leading heel strike / double
  support duration. The leading foot loads fast (slope 2 at the strike, as real loading is
  abrupt), the trailing foot unloads smoothly to exactly 0 at its toe-off;
* a heel impact transient: impact_fraction x body weight with shape u e^(1-u), u = dt / impact_time;
* the centre of pressure rolls from heel to forefoot: the heel's part of the foot load is
  1 - smoothstep((tau - 0.08) / 0.52) over stance fraction tau (foot flat ~8 %, heel off ~60 %).
"""
from __future__ import annotations

import math

import numpy as np

from hexo_common.joints import LEGS

from .gait_clock import GRAVITY, GaitClock


def _smoothstep01(x: float) -> float:
    x = min(1.0, max(0.0, x))
    return x * x * (3.0 - 2.0 * x)


class ShoeModel:
    """True (noise-free) shoe forces; sim_core adds sensor noise and the DBC quantization."""

    def __init__(self, weight_kg: float, impact_fraction: float = 0.15, impact_time_s: float = 0.008):
        if weight_kg <= 0:
            raise ValueError(f"weight_kg must be > 0, got {weight_kg}")
        self.mass = float(weight_kg)
        self.impact_fraction = float(impact_fraction)
        self.impact_time = float(impact_time_s)

    def load_shares(self, clock: GaitClock, t: float) -> np.ndarray:
        """Fraction of the body load carried by [left, right] foot (sums to 1 unless both swing)."""
        stride = {leg: clock.stride_at(leg, t)[0] for leg in LEGS}
        stance = {leg: t < stride[leg].t_toe_off for leg in LEGS}
        share = dict.fromkeys(LEGS, 0.0)
        if stance["left"] and stance["right"]:
            lead, trail = (("left", "right") if stride["left"].t_heel_strike > stride["right"].t_heel_strike
                           else ("right", "left"))
            ds = stride[trail].t_toe_off - stride[lead].t_heel_strike
            x = 1.0 if ds <= 0 else min(1.0, max(0.0, (t - stride[lead].t_heel_strike) / ds))
            share[lead] = 1.0 - (1.0 - x) ** 2
            share[trail] = 1.0 - share[lead]
        elif stance["left"]:
            share["left"] = 1.0
        elif stance["right"]:
            share["right"] = 1.0
        return np.array([share[leg] for leg in LEGS])

    def forces(self, clock: GaitClock, t: float, com_acc_z: float = 0.0) -> np.ndarray:
        """[[heel_L, forefoot_L], [heel_R, forefoot_R]] in N (>= 0)."""
        share = self.load_shares(clock, t)
        total = self.mass * max(0.0, GRAVITY + com_acc_z)
        out = np.zeros((2, 2))
        for k, leg in enumerate(LEGS):
            s, _ = clock.stride_at(leg, t)
            if t >= s.t_toe_off:
                continue
            tau = (t - s.t_heel_strike) / (s.t_toe_off - s.t_heel_strike)
            load = share[k] * total
            heel_part = 1.0 - _smoothstep01((tau - 0.08) / 0.52)
            u = (t - s.t_heel_strike) / self.impact_time
            impact = self.impact_fraction * self.mass * GRAVITY * u * math.exp(1.0 - u) if u < 12.0 else 0.0
            out[k, 0] = load * heel_part + impact
            out[k, 1] = load * (1.0 - heel_part)
        return out
