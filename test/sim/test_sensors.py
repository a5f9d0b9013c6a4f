"""Shoe forces, IMU and the exoskeleton coupling, checked against closed forms and the gait timeline."""
import math

import numpy as np
import pytest

from hexo_sim_node.exoskeleton import CMD_HOLD, CMD_TRACK, FAULTS, MODES, ExoParams, Exoskeleton
from hexo_common.joints import LEGS
from hexo_sim_node.gait_clock import GRAVITY
from hexo_sim_node.imu import PelvisImuModel, rotation_from_euler
from hexo_sim_node.shoes import ShoeModel
from hexo_sim_node.subjects import get_subject
from hexo_sim_node.wearer import VirtualWearer

SHOE_DT = 0.005  # SHOE_L/R are sent every 5 ms


@pytest.fixture(scope="module")
def walk():
    prof = get_subject("new_older_unstable")  # irregular steps make the timing non-trivial
    return prof, VirtualWearer(prof, seed=11)


def test_heel_strikes_and_toe_offs_in_the_shoes_coincide_with_the_joint_phase(walk):
    prof, w = walk
    shoes, imu = ShoeModel(prof.weight_kg), PelvisImuModel(prof)
    ts = np.arange(1.0, 30.0, SHOE_DT)
    f = np.array([shoes.forces(w.clock, t, imu.state(w.clock, t).com_acc_world[2]) for t in ts])  # (n, 2, 2)
    for k, leg in enumerate(LEGS):
        load = f[:, k, :].sum(axis=1)
        on = (load > 0).astype(int)
        rises = ts[1:][np.diff(on) == 1]
        falls = ts[1:][np.diff(on) == -1]
        strides = w.clock.strides_between(leg, ts[0] + SHOE_DT, ts[-1] - SHOE_DT)
        hs = np.array([s.t_heel_strike for s in strides])
        to = np.array([s.t_toe_off for s in strides if s.t_toe_off < ts[-1] - SHOE_DT])
        assert len(rises) == len(hs) and len(hs) > 15
        # the first sample with force is the first sample at or after the true strike
        assert np.all(rises - hs >= 0) and np.all(rises - hs < SHOE_DT + 1e-9)
        # and the true phase is 0 there, within one sample of phase
        for t in rises:
            z, rate = w.clock.phase(leg, t)
            assert z * (1.0 / rate) < SHOE_DT + 1e-9
        falls = falls[falls > to[0] - SHOE_DT][:len(to)]
        assert np.all(falls - to[:len(falls)] >= 0) and np.all(falls - to[:len(falls)] < SHOE_DT + 1e-9)


def test_heel_strikes_detectable_with_noise_by_a_simple_threshold(walk):
    """A 5 % body-weight threshold on noisy shoe data fires in the first sample that comes at
    least 1 ms after the strike (the heel load passes 5 % BW within 1 ms: loading slope + impact)."""
    prof, w = walk
    shoes, rng = ShoeModel(prof.weight_kg), np.random.default_rng(0)
    ts = np.arange(1.0, 20.0, SHOE_DT)
    heel = np.array([shoes.forces(w.clock, t)[0, 0] for t in ts]) + 2.0 * rng.standard_normal(ts.size)
    above = heel > 0.05 * prof.weight_kg * GRAVITY
    rises = ts[1:][np.diff(above.astype(int)) == 1]
    hs = np.array([s.t_heel_strike for s in w.clock.strides_between("left", ts[0] + SHOE_DT, ts[-1])])
    assert len(rises) == len(hs)
    assert np.all((rises - hs >= 0) & (rises - hs < SHOE_DT + 0.001))


def test_body_weight_shared_between_feet_and_rolled_heel_to_forefoot(walk):
    prof, w = walk
    shoes, imu = ShoeModel(prof.weight_kg, impact_fraction=0.0), PelvisImuModel(prof)
    double = single = 0
    for t in np.arange(2.0, 12.0, 0.003):
        az = imu.state(w.clock, t).com_acc_world[2]
        f = shoes.forces(w.clock, t, az)
        np.testing.assert_allclose(f.sum(), prof.weight_kg * (GRAVITY + az), rtol=1e-9)
        both = (f.sum(axis=1) > 0).all()
        double += both
        single += not both
    assert double > 0 and single > 2 * double  # double support ~20 % of the time
    # early stance: heel only; late stance: forefoot only
    s, _ = w.clock.stride_at("left", 5.0)
    early = shoes.forces(w.clock, s.t_heel_strike + 0.02 * (s.t_toe_off - s.t_heel_strike))[0]
    late = shoes.forces(w.clock, s.t_heel_strike + 0.9 * (s.t_toe_off - s.t_heel_strike))[0]
    assert early[1] == 0 and early[0] > 0 and late[0] == 0 and late[1] > 0


def test_mean_vertical_force_over_whole_strides_is_body_weight():
    """The COM returns to its height every step: the mean of m (g + a_z) is m g (plus impacts)."""
    prof = get_subject("train_3")
    w = VirtualWearer(prof, seed=1)
    shoes, imu = ShoeModel(prof.weight_kg, impact_fraction=0.0), PelvisImuModel(prof)
    hs = [s.t_heel_strike for s in w.clock.strides_between("left", 1.0, 12.0)]
    ts = np.arange(hs[0], hs[-1], 0.0005)
    total = np.mean([shoes.forces(w.clock, t, imu.state(w.clock, t).com_acc_world[2]).sum() for t in ts])
    assert total == pytest.approx(prof.weight_kg * GRAVITY, rel=0.01)


def test_imu_rates_integrate_to_its_orientation_and_gravity_is_measured():
    prof = get_subject("train_1")
    w = VirtualWearer(prof, seed=2)
    imu = PelvisImuModel(prof)
    h = 1e-5
    forces = []
    for t in np.linspace(2.0, 8.0, 37):
        st = imu.state(w.clock, t)
        assert np.linalg.norm(st.quaternion) == pytest.approx(1.0)
        # body angular rate from the orientation's derivative: [0, w] = 2 q* (x) dq/dt
        q0, q1 = imu.state(w.clock, t - h).quaternion, imu.state(w.clock, t + h).quaternion
        dq = (q1 - q0) / (2 * h)
        qw, qx, qy, qz = st.quaternion
        conj = np.array([[qw, qx, qy, qz], [-qx, qw, qz, -qy], [-qy, -qz, qw, qx], [-qz, qy, -qx, qw]])
        omega = 2.0 * (conj @ dq)
        if min(abs(t - s) for s in [w.clock.last_step_before(t)[0]]) > 2 * h:
            np.testing.assert_allclose(st.angular_rate, omega[1:], atol=1e-4)
        forces.append(st.specific_force)
        # quaternion and rotation matrix describe the same rotation
        r = rotation_from_euler(*st.euler)
        v = np.array([0.3, -0.2, 0.9])
        qv = np.concatenate([[0.0], v])
        mul = lambda a, b: np.array([a[0] * b[0] - a[1:] @ b[1:], *(a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:]))])
        rotated = mul(mul(st.quaternion, qv), st.quaternion * [1, -1, -1, -1])[1:]
        np.testing.assert_allclose(rotated, r @ v, atol=1e-12)
    mean_f = np.mean(forces, axis=0)
    assert mean_f[2] == pytest.approx(GRAVITY, abs=0.5)
    assert np.linalg.norm(mean_f[:2]) < 0.8


# ------------------------------------------------------------------ exoskeleton coupling
def _exo(mode="zero_force", **kw):
    return Exoskeleton(ExoParams(**kw), mode=mode, rng=np.random.default_rng(0), noise_scale=0.0)


def test_zero_force_torque_is_the_reference_mismatch():
    exo = _exo()
    qw, qdw = np.array([0.3, 0.2, -0.1, 0.9]), np.array([1.0, -2.0, 0.5, 3.0])
    ref, refd = np.array([0.35, 0.1, -0.1, 1.0]), np.array([0.8, -1.0, 0.0, 2.0])
    out = exo.step(0.0, qw, qdw)
    assert exo.state == MODES["INIT"] and np.all(out.torque == 0)
    for j in range(4):
        exo.command(j, ref[j], refd[j], CMD_TRACK, 0.2)
    out = exo.step(0.2, qw, qdw)
    assert exo.state == MODES["ZERO_FORCE"]
    k, d = exo.params.stiffness, exo.params.damping
    np.testing.assert_allclose(out.position, qw)  # the wearer walks freely
    np.testing.assert_allclose(out.torque, k * (ref - qw) + d * (refd - qdw))
    # counts quantization only
    assert np.all(np.abs(out.measured_position - qw) <= exo.params.encoder_resolution / 2 + 1e-15)


def test_assist_mode_pulls_the_joint_toward_the_reference():
    exo = _exo("assist", assist_fraction=0.25)
    qw, ref = np.array([0.3, 0.2, -0.1, 0.9]), np.array([0.5, 0.6, 0.1, 0.5])
    for j in range(4):
        exo.command(j, ref[j], 0.0, CMD_TRACK, 0.2)
    out = exo.step(0.2, qw, np.zeros(4))
    np.testing.assert_allclose(out.position, qw + 0.25 * (ref - qw))
    # the exo's spring balances the wearer: K (r - q) = K (1 - alpha) (r - q_w)
    np.testing.assert_allclose(out.torque, exo.params.stiffness * 0.75 * (ref - qw))


def test_safe_stop_turns_the_motors_off_until_the_operator_resets():
    exo = _exo()
    q = np.full(4, 0.2)
    for j in range(4):
        exo.command(j, 0.5, 0.0, CMD_TRACK, 0.2)
    assert np.all(exo.step(0.2, q, np.zeros(4)).torque != 0)
    exo.safe_stop(0, 0.21)  # reason NONE is not a stop
    assert exo.state == MODES["ZERO_FORCE"]
    exo.safe_stop(1, 0.21)
    for j in range(4):
        exo.command(j, 0.5, 0.0, CMD_TRACK, 0.22)  # references keep coming: still stopped
    out = exo.step(0.22, q, np.zeros(4))
    assert exo.state == MODES["SAFE_STOP"] and np.all(out.torque == 0) and not out.enabled.any()
    exo.operator_reset()
    for j in range(4):
        exo.command(j, 0.5, 0.0, CMD_TRACK, 0.23)
    out = exo.step(0.23, q, np.zeros(4))
    assert exo.state == MODES["ZERO_FORCE"] and np.all(out.torque != 0)


def test_reference_timeout_is_a_counted_fault_and_a_latched_safe_stop():
    exo = _exo(command_timeout_s=0.05)
    q = np.full(4, 0.2)
    for j in range(4):
        exo.command(j, 0.4, 0.0, CMD_TRACK, 0.2)
    exo.step(0.2, q, np.zeros(4))
    out = exo.step(0.26, q, np.zeros(4))
    assert np.all(out.torque == 0) and out.fault.all() and exo.command_timeouts == 4
    assert (FAULTS["COMMAND_TIMEOUT"], 0) in exo.active_faults(0.26) and exo.state == MODES["SAFE_STOP"]
    exo.step(0.30, q, np.zeros(4))
    assert exo.command_timeouts == 4  # one timeout per outage, not per sample
    for j in range(4):  # commands come back: the drives stay off (never resume on their own)
        exo.command(j, 0.4, 0.0, CMD_TRACK, 0.31)
    out = exo.step(0.31, q, np.zeros(4))
    assert np.all(out.torque == 0) and not out.enabled.any() and out.fault.all()
    exo.operator_reset()
    for j in range(4):
        exo.command(j, 0.4, 0.0, CMD_TRACK, 0.32)
    out = exo.step(0.32, q, np.zeros(4))
    assert np.all(out.torque != 0) and not out.fault.any() and exo.state == MODES["ZERO_FORCE"]


def test_hold_mode_holds_the_position_where_it_started():
    exo = _exo()
    exo.command(0, 0.4, 0.0, CMD_TRACK, 0.2)
    exo.step(0.2, np.full(4, 0.3), np.zeros(4))
    exo.command(0, 0.9, 1.0, CMD_HOLD, 0.21)
    out = exo.step(0.21, np.full(4, 0.35), np.zeros(4))
    assert out.reference[0] == pytest.approx(0.3)
    assert out.torque[0] == pytest.approx(exo.params.stiffness[0] * (0.3 - 0.35))


def test_exo_config_errors_are_named():
    with pytest.raises(ValueError, match="unknown key.*stifness"):
        ExoParams.from_config({"stifness": 1})
    with pytest.raises(ValueError, match="4 values"):
        ExoParams.from_config({"stiffness_nm_per_rad": [1, 2]})


def test_shank_imu_is_the_second_derivative_of_the_leg_kinematics():
    from hexo_sim_node.imu import ShankImuModel

    prof = get_subject("train_2")
    w = VirtualWearer(prof, seed=3)
    pelvis, shank = PelvisImuModel(prof), ShankImuModel(prof, "left")
    lt, d = 0.245 * prof.height_m, 0.6 * 0.246 * prof.height_m

    def point(t):  # IMU position relative to the hip, sagittal plane (x forward, z up)
        hip, knee = w.state(t).position[:2]
        s = hip - knee
        return np.array([lt * math.sin(hip) + d * math.sin(s), 0.0, -lt * math.cos(hip) - d * math.cos(s)])

    h = 2e-4
    for t in np.linspace(3.1, 5.3, 9):
        if abs(t - w.clock.last_step_before(t)[0]) < 3 * h:
            continue
        p = pelvis.state(w.clock, t)
        st = shank.state(w, t, p)
        acc = (point(t + h) - 2 * point(t) + point(t - h)) / h ** 2 + p.com_acc_world
        pitch = st.euler[1]
        r = np.array([[math.cos(pitch), 0, math.sin(pitch)], [0, 1, 0], [-math.sin(pitch), 0, math.cos(pitch)]])
        np.testing.assert_allclose(st.specific_force, r.T @ (acc + [0, 0, GRAVITY]), atol=0.05)
        vel = w.state(t).velocity
        assert st.angular_rate[1] == pytest.approx(-(vel[0] - vel[1]))


def test_shank_gyro_peaks_in_mid_swing():
    from hexo_sim_node.imu import ShankImuModel

    prof = get_subject("train_1")
    w = VirtualWearer(prof, seed=3)
    pelvis, shank = PelvisImuModel(prof), ShankImuModel(prof, "left")
    for s in w.clock.strides_between("left", 2.0, 8.0):
        ts = s.t_heel_strike + np.linspace(0, 1, 100, endpoint=False) * s.duration
        forward = [-shank.state(w, t, pelvis.state(w.clock, t)).angular_rate[1] for t in ts]
        z_peak = np.argmax(forward) / 100
        assert s.stance_fraction < z_peak < 0.9
