"""Reference generator: the ProMP mean per leg phase, continuity at hand-overs, hold, limits."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hexo_motion.core.basis import VonMisesBasis
from hexo_motion.core.reference_generator import STATUS_HOLD, STATUS_LIMITED, STATUS_OK, ReferenceGenerator
from hexo_motion.core.safety import JointLimits, TrustRegion

JOINTS = ["left_hip", "left_knee", "right_hip", "right_knee"]
LEGS = {"left_hip": "left", "left_knee": "left", "right_hip": "right", "right_knee": "right"}
N, H = 8, 0.3


def _weights(rng):
    z = np.arange(N) / N
    hip = 0.2 + 0.35 * np.cos(2 * np.pi * z)
    knee = 0.5 - 0.45 * np.cos(2 * np.pi * (z - 0.1))
    return np.concatenate([hip, knee, hip, knee]) + 0.01 * rng.standard_normal(4 * N)


def _generator(limits=None, **kw):
    rng = np.random.default_rng(3)
    limits = limits or JointLimits(JOINTS, [-1.0, -0.1, -1.0, -0.1], [1.5, 1.8, 1.5, 1.8], [8.0, 12.0, 8.0, 12.0])
    return ReferenceGenerator(JOINTS, LEGS, VonMisesBasis(N, H), _weights(rng), 0.01 * np.eye(4 * N), limits, **kw)


def _manual_phi(z):
    """Independent evaluation of Eq. 5-6 (no shift trick)."""
    b = np.exp(np.cos(2 * np.pi * (z - np.arange(N) / N)) / H)
    return b / b.sum()


def _walk(gen, t_end, period_left=1.0, period_right=1.0, dt=0.002, offset=0.5, events=(), anchor_left=None):
    """Drive both legs' phase like a gait-phase node would (re-anchored at each strike).

    anchor_left: the period the left leg's phase re-anchors with (its strikes), if it differs from
    the period its phase rate assumes (a cycle that ends before the phase reaches 1)."""
    out = []
    events = dict(events)
    anchor_left = anchor_left or period_left
    for k in range(int(round(t_end / dt))):
        t = k * dt
        cycle_t = t % anchor_left
        gen.set_phase("left", min(cycle_t / period_left, 0.999), 1.0 / period_left, t)
        gen.set_phase("right", ((t / period_right) + offset) % 1.0, 1.0 / period_right, t)
        if k in events:
            events[k](gen)
        out.append(gen.reference(t))
    return out


def _max_step(refs, dt=0.002):
    pos = np.array([r.position for r in refs])
    vel = np.array([r.velocity for r in refs])
    return np.abs(np.diff(pos, axis=0)).max(), np.abs(np.diff(vel, axis=0)).max() / dt


def test_reference_is_the_promp_mean_at_each_legs_phase():
    gen = _generator()
    gen.set_phase("left", 0.3, 1.0, 0.0)
    gen.set_phase("right", 0.8, 1.0, 0.0)
    ref = gen.reference(0.0)
    W = gen.mean_weights.reshape(4, N)
    expected = [W[0] @ _manual_phi(0.3), W[1] @ _manual_phi(0.3), W[2] @ _manual_phi(0.8), W[3] @ _manual_phi(0.8)]
    np.testing.assert_allclose(ref.position, expected, rtol=1e-12)
    assert ref.status == STATUS_OK
    np.testing.assert_allclose(ref.sigma[0], np.sqrt(0.01 * np.sum(_manual_phi(0.3) ** 2)), rtol=1e-10)


def test_nothing_is_emitted_before_every_leg_has_a_phase():
    gen = _generator()
    gen.set_phase("left", 0.3, 1.0, 0.0)
    assert gen.reference(0.0) is None


def test_velocity_is_the_time_derivative_of_position():
    gen = _generator()
    refs = _walk(gen, 0.9, period_left=1.2, period_right=1.2)
    pos = np.array([r.position for r in refs])
    vel = np.array([r.velocity for r in refs])
    fd = np.gradient(pos, 0.002, axis=0)
    # Heel strikes inside the window are blended with a constant-velocity hand-over: O(accel*dt).
    np.testing.assert_allclose(vel[5:-5], fd[5:-5], atol=5e-3 * np.abs(vel).max())


def _handover_walk(blend_phase):
    gen = _generator(trust_radius=100.0, blend_phase=blend_phase)    # continuity, not the trust region
    shifted = gen.mean_weights.reshape(4, N)[:2].reshape(-1) + 0.15       # a big change of the left leg
    events = {300: lambda g: g.set_weights("left", shifted, version=1)}
    # The left phase assumes a 1.1 s cycle but strikes come every 1.0 s: z jumps from ~0.91 to 0.
    return gen, shifted, _walk(gen, 3.0, period_left=1.1, anchor_left=1.0, events=events)


def test_new_weights_and_phase_reanchoring_keep_position_and_velocity_continuous():
    baseline_step, _ = _max_step(_walk(_generator(), 3.0))
    gen, shifted, refs = _handover_walk(blend_phase=0.1)
    assert gen.counters["weights_adopted"] == 1
    assert gen.counters["heel_strikes"] >= 2
    step, accel = _max_step(refs)
    _, _, jumpy = _handover_walk(blend_phase=1e-3)        # (almost) no blending: the counterfactual
    jump_step, jump_accel = _max_step(jumpy)
    assert jump_step > 0.15                               # the hand-over really is a jump unblended
    assert step < 3 * baseline_step                       # blended: no sample moves more than walking does
    assert accel < jump_accel / 4                         # and velocity changes smoothly
    # After the blend the new weights are in use exactly.
    z = (2.998 % 1.0) / 1.1
    np.testing.assert_allclose(refs[-1].position[0], shifted[:N] @ _manual_phi(z), atol=1e-9)


def test_weights_are_adopted_only_at_the_next_heel_strike():
    gen = _generator()
    _walk(gen, 0.5)
    before = gen.reference(0.498).position.copy()
    gen.set_weights("left", np.zeros(2 * N) + 0.5)
    gen.set_phase("left", 0.5, 1.0, 0.5)
    gen.set_phase("right", 0.0, 1.0, 0.5)
    np.testing.assert_allclose(gen.reference(0.5).position[:2], before[:2], atol=0.03)
    assert gen.counters["weights_adopted"] == 0


def test_weights_arriving_just_after_a_heel_strike_are_adopted_at_once_and_blended():
    gen = _generator(trust_radius=100.0)
    _walk(gen, 1.02)                                   # left leg struck at t = 1.0: phase 0.02 now
    before = gen.reference(1.02)
    new = gen.mean_weights.reshape(4, N)[:2].reshape(-1) + 0.2
    gen.set_weights("left", new)
    gen.set_phase("left", 0.022, 1.0, 1.022)
    gen.set_phase("right", 0.522, 1.0, 1.022)
    after = gen.reference(1.022)
    assert gen.counters["weights_adopted"] == 1
    # Continuous at the switch (one 2 ms step of walking), then the new weights exactly.
    assert np.abs(after.position[:2] - before.position[:2]).max() < 0.02
    gen.set_phase("left", 0.3, 1.0, 1.3)
    gen.set_phase("right", 0.8, 1.0, 1.3)
    np.testing.assert_allclose(gen.reference(1.3).position[0], new[:N] @ _manual_phi(0.3), atol=1e-9)


def test_invalid_weights_are_rejected_with_a_reason():
    gen = _generator()
    ok, reason, _ = gen.set_weights("left", np.full(2 * N, np.nan))
    assert not ok and "NaN" in reason
    ok, reason, _ = gen.set_weights("left", np.zeros(3))
    assert not ok and "expected 16" in reason
    ok, reason, _ = gen.set_weights("middle", np.zeros(2 * N))
    assert not ok and "unknown leg" in reason
    assert gen.counters["weights_rejected"] == 3


def test_trust_region_projects_far_weights_onto_its_boundary():
    tr = TrustRegion(np.zeros(3), np.diag([1.0, 4.0, 9.0]), max_distance=2.0)
    projected, d, clipped = tr.project(np.array([0.0, 0.0, 30.0]))    # 10 sigma along the 3rd axis
    assert clipped and d == pytest.approx(10.0)
    np.testing.assert_allclose(projected, [0.0, 0.0, 6.0])
    assert tr.distance(projected) == pytest.approx(2.0)
    inside, _, clipped = tr.project(np.array([1.0, 1.0, 1.0]))
    assert not clipped and np.allclose(inside, 1.0)


def test_stale_phase_holds_the_last_reference_and_resumes_smoothly():
    gen = _generator()
    refs = _walk(gen, 0.4)
    last = refs[-1].position.copy()
    held = gen.reference(0.4 + 0.2)            # no phase for 0.2 s > stale_timeout
    assert held.status == STATUS_HOLD
    np.testing.assert_allclose(held.position, last)
    np.testing.assert_allclose(held.velocity, 0.0)
    assert gen.counters["stale_holds"] == 2    # both legs went stale
    gen.set_phase("left", 0.7, 1.0, 0.7)
    gen.set_phase("right", 0.2, 1.0, 0.7)
    resumed = gen.reference(0.7)
    assert resumed.status == STATUS_OK
    np.testing.assert_allclose(resumed.position, last, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.3, 3.0))
def test_references_never_exceed_limits_even_with_adversarial_weights(seed, period):
    limits = JointLimits(JOINTS, [-0.3, 0.0, -0.3, 0.0], [0.6, 1.2, 0.6, 1.2], [3.0, 6.0, 3.0, 6.0])
    gen = _generator(limits=limits, trust_radius=1e6)       # let the weights through: limits must hold
    rng = np.random.default_rng(seed)
    events = {k: (lambda g, w=rng.normal(0, 50, 2 * N), leg=("left", "right")[k % 2]: g.set_weights(leg, w))
              for k in range(0, 1500, 97)}
    refs = _walk(gen, 3.0, period_left=period, period_right=period * 1.1, events=events)
    pos = np.array([r.position for r in refs])
    vel = np.array([r.velocity for r in refs])
    assert np.all(pos >= limits.position_min) and np.all(pos <= limits.position_max)
    assert np.all(np.abs(vel) <= limits.velocity_max)
    assert any(r.status == STATUS_LIMITED for r in refs)
    assert gen.counters["limited_samples"] > 0


def test_limits_config_errors_name_the_problem():
    with pytest.raises(ValueError, match="position_min must be below"):
        JointLimits(["a"], [1.0], [0.0], [1.0])
    with pytest.raises(ValueError, match="expected 2"):
        JointLimits(["a", "b"], [0.0], [1.0, 1.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="missing for joints"):
        JointLimits.from_dict(["a", "b"], {"a": {"position_min": 0, "position_max": 1, "velocity_max": 1}})
