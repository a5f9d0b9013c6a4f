"""The motion envelope's bounds hold on every output sample for arbitrary input sequences
(hypothesis), it reproduces a feasible trajectory exactly, and it approaches a jump without
overshoot. Bounds are checked from the output positions alone (independent of the class's state)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hexo_common.envelope import MotionEnvelope, stopping_distance, velocity_for_distance
from hexo_common.joint_limits import JointLimit, JointLimits, JointLimitsError

NAMES = ("left_hip", "left_knee", "right_hip", "right_knee")
LIMITS = JointLimits([
    JointLimit("left_hip", -0.5, 1.2, 6.0, 250.0),
    JointLimit("left_knee", -0.05, 1.6, 10.0, 400.0),
    JointLimit("right_hip", -0.5, 1.2, 6.0, 250.0),
    JointLimit("right_knee", -0.05, 1.6, 10.0, 400.0),
])
TOL = 1e-9


def assert_within_envelope(positions: np.ndarray, v0: np.ndarray, env: MotionEnvelope, q0: np.ndarray) -> None:
    """positions: (K, J) outputs after reset(q0, v0). Checks every bound on every sample."""
    dt = env.dt
    q = np.vstack([q0, positions])
    v = np.diff(q, axis=0) / dt
    v = np.vstack([v0, v])
    assert np.all(positions >= env.position_min - TOL) and np.all(positions <= env.position_max + TOL)
    assert np.all(np.abs(v[1:]) <= env.velocity_max * (1 + 1e-12) + TOL), np.abs(v[1:]).max(axis=0)
    dv = np.abs(np.diff(v, axis=0))
    assert np.all(dv <= env.acceleration_max * dt * (1 + 1e-9) + 1e-7), (dv / dt).max(axis=0)


values = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64),
                   st.floats(-3.0, 3.0), st.sampled_from([0.0, 2.2, -0.6, 1e9, -1e300]))


@settings(max_examples=300, deadline=None)
@given(q0=st.lists(st.floats(-5, 5), min_size=4, max_size=4),
       v0=st.lists(st.one_of(st.floats(-50, 50), st.just(float("nan"))), min_size=4, max_size=4),
       seq=st.lists(st.tuples(st.lists(values, min_size=4, max_size=4), st.lists(values, min_size=4, max_size=4)),
                    min_size=1, max_size=60),
       dt=st.sampled_from([0.002, 0.005, 0.0001, 0.1]))
def test_bounds_hold_for_arbitrary_targets(q0, v0, seq, dt):
    env = MotionEnvelope(LIMITS, NAMES, dt)
    env.reset(q0, v0)
    start_q, start_v = env.position.copy(), env.velocity.copy()
    out = np.array([env.step(t, tv).position for t, tv in seq])
    assert_within_envelope(out, start_v, env, start_q)


@settings(max_examples=100, deadline=None)
@given(jumps=st.lists(st.tuples(st.integers(1, 200), st.lists(st.floats(-1.0, 2.5), min_size=4, max_size=4)),
                      min_size=1, max_size=8))
def test_bounds_hold_for_long_holds_and_jumps(jumps):
    """Piecewise-constant targets held for many samples (a hold, then a resume far away)."""
    env = MotionEnvelope(LIMITS, NAMES, 0.002)
    env.reset([0.0] * 4)
    out = [env.step(target).position for n, target in jumps for _ in range(n)]
    assert_within_envelope(np.array(out), np.zeros(4), env, np.zeros(4))


def test_feasible_trajectory_is_reproduced_exactly():
    dt = 0.002
    env = MotionEnvelope(LIMITS, NAMES, dt)
    t = np.arange(0, 3, dt)
    w = 2 * np.pi * 0.9  # a 1.1 s stride
    amp = np.array([0.4, 0.6, 0.4, 0.6])
    mid = np.array([0.3, 0.6, 0.3, 0.6])
    q = mid + amp * np.sin(w * t[:, None] + np.array([0, 1, np.pi, np.pi + 1]))
    dq = amp * w * np.cos(w * t[:, None] + np.array([0, 1, np.pi, np.pi + 1]))
    env.reset(q[0], dq[0])
    out = np.array([env.step(q[k], dq[k]).position for k in range(1, len(t))])
    assert np.max(np.abs(out - q[1:])) < 1e-12
    assert env.limited_samples == 0


def test_jump_is_approached_at_the_limits_without_overshoot():
    dt = 0.002
    env = MotionEnvelope(LIMITS, NAMES, dt)
    env.reset([0.0, 0.0, 0.0, 0.0])
    target = np.array([1.0, 1.5, -0.4, 0.0])
    out = np.array([env.step(target).position for _ in range(1000)])
    assert np.all(out[:, :3] * np.sign(target[:3]) <= np.abs(target[:3]) + 1e-12)   # never past the target
    assert np.allclose(out[-1], target, atol=1e-12)
    # Time-optimal bound: from rest, reaching 1.5 rad at 10 rad/s, 400 rad/s^2 takes >= 0.175 s.
    k_knee = int(np.argmax(np.abs(out[:, 1] - 1.5) < 1e-9))
    assert 0.175 <= (k_knee + 1) * dt <= 0.175 * 1.25


def test_nan_target_brakes_to_a_stop():
    env = MotionEnvelope(LIMITS, NAMES, 0.002)
    env.reset([0.5] * 4, [5.0, 8.0, -5.0, -8.0])
    out = np.array([env.step([math.nan] * 4).position for _ in range(100)])
    v = np.diff(out, axis=0) / 0.002
    assert np.allclose(v[-10:], 0.0)
    # braking distance at full deceleration from 5 rad/s at 250 rad/s^2 is about 0.05 rad
    assert abs(out[-1, 0] - 0.5) < 0.06


def test_stop_inside_range_from_full_speed_toward_the_limit():
    env = MotionEnvelope(LIMITS, NAMES, 0.002)
    env.reset([1.1, 1.5, -0.4, 0.0], [6.0, 10.0, -6.0, -10.0])   # heading out at full speed
    out = np.array([env.step([5.0, 5.0, -5.0, -5.0]).position for _ in range(200)])
    assert np.all(out <= env.position_max) and np.all(out >= env.position_min)
    assert np.allclose(out[-1], [1.2, 1.6, -0.5, -0.05])


@pytest.mark.parametrize("v", [0.0, 0.1, 0.39, 0.4, 0.41, 3.0, 9.99, -4.2])
def test_stopping_distance_matches_a_simulated_brake(v):
    dt, u = 0.002, 0.4
    d, vel = 0.0, v
    while True:                                   # this step's move, then brake by u per step
        d += vel * dt
        nxt = max(abs(vel) - u, 0.0) * np.sign(vel)
        if nxt == 0.0:
            break
        vel = nxt
    assert stopping_distance(np.array(v), u, dt) == pytest.approx(d, abs=1e-15)
    assert velocity_for_distance(np.array(d), u, dt) == pytest.approx(v if abs(v) > 0 else 0.0, abs=1e-9)


def test_limits_are_bound_by_name_not_position():
    env = MotionEnvelope(LIMITS, ("right_knee", "left_hip", "left_knee", "right_hip"), 0.002)
    assert list(env.position_max) == [1.6, 1.2, 1.6, 1.2]
    with pytest.raises(JointLimitsError, match="no joint limits for joint 'ankle'"):
        MotionEnvelope(LIMITS, ("left_hip", "ankle"), 0.002)


def test_step_before_reset_and_bad_inputs_are_refused():
    env = MotionEnvelope(LIMITS, NAMES, 0.002)
    with pytest.raises(RuntimeError, match="before reset"):
        env.step([0.0] * 4)
    with pytest.raises(ValueError, match="finite positions"):
        env.reset([0.0, math.nan, 0.0, 0.0])
    env.reset([0.0] * 4)
    with pytest.raises(ValueError, match="4 targets"):
        env.step([0.0] * 3)
    with pytest.raises(ValueError, match="dt"):
        MotionEnvelope(LIMITS, NAMES, 0.0)
