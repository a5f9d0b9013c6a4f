"""The motion envelope: a commanded joint position that cannot step, whatever it is asked to do.

`MotionEnvelope` turns any sequence of requested positions (targets) into commanded positions
q_0, q_1, ... at a fixed sample period dt, such that for every joint and every sample k,
BY CONSTRUCTION (not by checking the inputs):

    position_min <= q_k <= position_max
    |q_k - q_{k-1}|                      <= velocity_max * dt
    |(q_k - q_{k-1}) - (q_{k-1} - q_{k-2})| <= acceleration_max * dt^2

with v_k = (q_k - q_{k-1}) / dt (v_0 = the velocity given to `reset`). The targets may be
anything: jumps, NaN, infinities, values outside the limits, a velocity hint that contradicts the
positions. A non-finite target brakes the joint to a stop where it is.

How. Each step picks the next velocity v' from the interval the three bounds allow:
  * acceleration: v' in [v - u, v + u], u = acceleration_max * dt;
  * velocity:     |v'| <= velocity_max;
  * position:     the joint must still be able to stop inside the range. Braking at full
    deceleration from v' after the step ends at q + S(v'), where S(v) = dt * (n+1) * (v - u n / 2),
    n = floor(|v| / u) (sign-symmetric, strictly increasing), so v' <= S^-1(position_max - q) and
    v' >= S^-1(position_min - q). Full braking keeps this true from one step to the next, so the
    interval is never empty once the state is inside the range (`reset` clips it there).
Inside that interval v' is the velocity that follows the target: the target's own velocity plus
the braking-aware closing speed S_l^-1(error) with a look-ahead deceleration of
`lookahead * acceleration_max` (so a far target is approached without overshoot, and a target
that moves within the limits is reproduced exactly: the error is then below the linear range of
S_l and the step equals the target's own step).

The same class runs in the ProMP generator (its published reference) and, independently, in the
CAN bridge right before a command frame is encoded, from the joint's measured position.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

from .joint_limits import JointLimits


def stopping_distance(v: float, u: float, dt: float) -> float:
    """Distance (rad) covered from velocity `v` (rad/s) when every later step changes the velocity
    by `u` (rad/s) toward zero, including this step's own move v*dt: S(v) = dt (n+1)(|v| - u n/2),
    n = floor(|v|/u), signed like v."""
    a = abs(v)
    n = math.floor(a / u)
    return math.copysign(dt * (n + 1.0) * (a - u * n / 2.0), v)


def velocity_for_distance(d: float, u: float, dt: float) -> float:
    """Inverse of `stopping_distance` in v: the velocity (rad/s) whose stopping distance is `d` (rad)."""
    a = abs(d)
    n = math.floor((math.sqrt(1.0 + 8.0 * a / (dt * u)) - 1.0) / 2.0)
    return math.copysign(a / (dt * (n + 1.0)) + u * n / 2.0, d)


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


@dataclasses.dataclass
class EnvelopeStep:
    """One commanded sample: position (rad), velocity (rad/s) = (q_k - q_{k-1}) / dt, and per
    joint whether the envelope changed what was asked (rate, acceleration or position bound)."""

    position: np.ndarray
    velocity: np.ndarray
    limited: np.ndarray


class MotionEnvelope:
    """Position/velocity/acceleration bounds on a commanded position stream (see module doc).

    Args:
      limits: the joints' limits, looked up by name.
      joint_names: the order of the arrays passed to `reset` and `step`.
      dt: the sample period (s) the bounds are enforced for: one call of `step` is one sample.
      lookahead: fraction of acceleration_max used to plan the approach of a far target (0, 1].
    Raises JointLimitsError when a joint has no limits, ValueError for a bad dt or lookahead.
    """

    def __init__(self, limits: JointLimits, joint_names: Sequence[str], dt: float, lookahead: float = 0.5):
        if not (isinstance(dt, (int, float)) and np.isfinite(dt) and dt > 0):
            raise ValueError(f"envelope sample period dt must be a positive number of seconds, got {dt!r}")
        if not 0.0 < lookahead <= 1.0:
            raise ValueError(f"envelope lookahead must be in (0, 1], got {lookahead}")
        self.joint_names = tuple(joint_names)
        if len(set(self.joint_names)) != len(self.joint_names):
            raise ValueError(f"joint names must be unique, got {list(self.joint_names)}")
        arr = limits.arrays(self.joint_names)
        self.position_min, self.position_max = arr["position_min"], arr["position_max"]
        self.velocity_max, self.acceleration_max = arr["velocity_max"], arr["acceleration_max"]
        self.dt = float(dt)
        self.lookahead = float(lookahead)
        u = self.acceleration_max * self.dt                       # velocity change per sample
        # Per joint (pmin, pmax, vmax, u, u_plan) as floats: the step runs at 200-500 Hz, on 4 joints.
        self._joint = [tuple(float(x) for x in row) for row in
                       zip(self.position_min, self.position_max, self.velocity_max, u, u * self.lookahead)]
        self._q: list[float] | None = None
        self._v: list[float] = [0.0] * len(self.joint_names)
        self.limited_samples = 0

    @property
    def position(self) -> np.ndarray | None:
        """Last commanded position per joint (rad); None before `reset`."""
        return None if self._q is None else np.array(self._q)

    @property
    def velocity(self) -> np.ndarray:
        """Last commanded velocity per joint, (q_k - q_(k-1)) / dt (rad/s)."""
        return np.array(self._v)

    @property
    def started(self) -> bool:
        return self._q is not None

    def reset(self, position: Sequence[float], velocity: Sequence[float] | None = None) -> EnvelopeStep:
        """Start (or restart) from `position` (rad) moving at `velocity` (rad/s, default 0): the
        joint's measured or currently commanded state. Clipped into the limits; a non-finite
        position is refused (ValueError), a non-finite velocity counts as 0. Returns the start
        state as sample 0 (limited where it had to be clipped)."""
        q = np.asarray(position, dtype=float).reshape(-1)
        if q.shape != (len(self.joint_names),) or not np.all(np.isfinite(q)):
            raise ValueError(f"envelope reset needs {len(self.joint_names)} finite positions, got {list(q)}")
        v = np.zeros_like(q) if velocity is None else np.asarray(velocity, dtype=float).reshape(-1)
        if v.shape != q.shape:
            raise ValueError(f"envelope reset: {v.size} velocities for {q.size} joints")
        v = np.where(np.isfinite(v), v, 0.0)
        self._q, self._v = [], []
        for j, (pmin, pmax, vmax, u, _) in enumerate(self._joint):
            qj = _clip(float(q[j]), pmin, pmax)
            # The state must be able to stop inside the range (the invariant `step` keeps).
            lo = max(-vmax, velocity_for_distance(pmin - qj, u, self.dt))
            hi = min(vmax, velocity_for_distance(pmax - qj, u, self.dt))
            self._q.append(qj)
            self._v.append(_clip(float(v[j]), lo, hi))
        return EnvelopeStep(np.array(self._q), np.array(self._v), np.abs(np.array(self._q) - q) > 1e-12)

    def step(self, target: Sequence[float], target_velocity: Sequence[float] | None = None) -> EnvelopeStep:
        """The next commanded sample toward `target` (rad); `target_velocity` (rad/s) is the target's
        own rate (feed-forward; default 0). Non-finite entries: that joint brakes to a stop.
        Raises RuntimeError before `reset`, ValueError for a wrong array length."""
        if self._q is None:
            raise RuntimeError("MotionEnvelope.step before reset(): the envelope must start from a known position")
        J = len(self.joint_names)
        r = np.asarray(target, dtype=float).reshape(-1)
        vr = np.zeros(J) if target_velocity is None else np.asarray(target_velocity, dtype=float).reshape(-1)
        if r.shape != (J,) or vr.shape != (J,):
            raise ValueError(f"envelope step needs {J} targets and velocities, got {r.size} and {vr.size}")
        dt = self.dt
        q_out, v_out, limited = [0.0] * J, [0.0] * J, [False] * J
        for j, (pmin, pmax, vmax, u, u_plan) in enumerate(self._joint):
            q, v = self._q[j], self._v[j]
            rj, vrj = float(r[j]), float(vr[j])
            finite = math.isfinite(rj)
            if finite:
                vrj = _clip(vrj, -vmax, vmax) if math.isfinite(vrj) else 0.0
                # Wanted: follow the target's velocity and close the error, braking-aware.
                wanted = vrj + velocity_for_distance(_clip(rj, pmin, pmax) - q - vrj * dt, u_plan, dt)
            else:
                wanted = 0.0                                   # brake to a stop where it is
            # Allowed: acceleration, velocity, and stop-inside-the-range bounds.
            acc_lo, acc_hi = max(v - u, -vmax), min(v + u, vmax)
            lo = max(acc_lo, velocity_for_distance(pmin - q, u, dt))
            hi = min(acc_hi, velocity_for_distance(pmax - q, u, dt))
            v_next = _clip(wanted, lo, hi) if lo <= hi else _clip(0.0, acc_lo, acc_hi)
            q_next = _clip(q + v_next * dt, pmin, pmax)
            q_out[j], v_out[j] = q_next, (q_next - q) / dt
            limited[j] = not finite or abs(q_next - rj) > 1e-9
        self._q, self._v = q_out, v_out
        if any(limited):
            self.limited_samples += 1
        return EnvelopeStep(np.array(q_out), np.array(v_out), np.array(limited))
