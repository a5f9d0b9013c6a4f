"""Pelvis/trunk IMU and back force sensors consistent with the walking motion.

The pelvis moves with the gait timeline (GaitClock): step phase p (0 at every heel strike of
either foot) and left stride phase z. Centre-of-mass model, amplitudes for a 0.93 m leg at
1.2 m/s scaled with leg length and speed (Winter 1991; Orendurff et al. 2004):

* vertical: z = -A_z cos(2 pi (p - d)), lowest in mid double support (d = half of it);
* forward speed fluctuation: v_x = v + B cos(2 pi (p - d)) (fastest at the lowest point);
* lateral sway at stride frequency: y = A_y sin(2 pi z), over the left foot in left stance;
* pelvis roll (obliquity) and yaw (rotation) at stride frequency, tilt (pitch) at step frequency.

Accelerations and angular rates are the analytic derivatives (step and stride rates are constant
between heel strikes), so the IMU's rates integrate to its orientation and its specific force is
R^T (a + g z_hat): gravity plus the oscillation, in the IMU frame (x forward, y left, z up).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hexo_common.joints import LEGS

from .gait_clock import GRAVITY, GaitClock
from .subjects import SubjectProfile

TWO_PI = 2.0 * math.pi


@dataclass
class ImuState:
    specific_force: np.ndarray    # (3,) m/s^2, IMU frame
    angular_rate: np.ndarray      # (3,) rad/s, IMU frame
    quaternion: np.ndarray        # (4,) w, x, y, z: IMU frame -> world (z up)
    com_acc_world: np.ndarray     # (3,) m/s^2, world frame (no gravity)
    euler: np.ndarray             # (3,) roll, pitch, yaw (rad)


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """(w, x, y, z) of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def rotation_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


class PelvisImuModel:
    def __init__(self, profile: SubjectProfile, double_support_fraction_of_step: float = 0.2):
        self.profile = profile
        self.delay = 0.5 * double_support_fraction_of_step

    def state(self, clock: GaitClock, t: float) -> ImuState:
        p = self.profile
        v = max(0.2, p.speed_at(t))
        leg_scale = p.leg_length_m / 0.93
        a_z_amp = 0.020 * leg_scale * math.sqrt(v / 1.2)   # m
        b_amp = 0.08 * v / 1.2                              # m/s
        a_y_amp = 0.025 * math.sqrt(1.2 / v)                # m
        roll_amp, pitch_amp, yaw_amp = math.radians(3.5), math.radians(1.5), math.radians(4.0) * v / 1.2

        t_step, step_dur = clock.last_step_before(t)
        ws = TWO_PI / step_dur                              # step angular frequency
        ps = TWO_PI * ((t - t_step) / step_dur - self.delay)
        z_left, zdot_left = clock.phase("left", t)
        wz = TWO_PI * zdot_left
        pz = TWO_PI * z_left

        acc = np.array([-b_amp * ws * math.sin(ps),
                        -a_y_amp * wz * wz * math.sin(pz),
                        a_z_amp * ws * ws * math.cos(ps)])
        roll, droll = roll_amp * math.sin(pz), roll_amp * wz * math.cos(pz)
        pitch, dpitch = pitch_amp * math.cos(ps), -pitch_amp * ws * math.sin(ps)
        yaw, dyaw = yaw_amp * math.sin(pz + math.pi / 2), yaw_amp * wz * math.cos(pz + math.pi / 2)

        rot = rotation_from_euler(roll, pitch, yaw)
        f_body = rot.T @ (acc + np.array([0.0, 0.0, GRAVITY]))
        sr, cr, sp, cp = math.sin(roll), math.cos(roll), math.sin(pitch), math.cos(pitch)
        omega = np.array([droll - dyaw * sp, dpitch * cr + dyaw * cp * sr, -dpitch * sr + dyaw * cp * cr])
        return ImuState(specific_force=f_body, angular_rate=omega, quaternion=quaternion_from_euler(roll, pitch, yaw),
                        com_acc_world=acc, euler=np.array([roll, pitch, yaw]))


class BackForceSensors:
    """Three six-axis sensors between the wearer's back and the backpack (ARM, battery).

    Each carries a third of the backpack's inertial + gravity load in the pelvis frame:
    F_i = (m / 3) * specific force, T_i = r_i x F_i with r_i from sensor i to the pack's centre
    of mass. Standing still, F_z = m g / 3 on each sensor.
    """

    def __init__(self, backpack_mass_kg: float = 9.0,
                 lever_arms_m=((-0.12, 0.12, 0.15), (-0.12, 0.0, 0.05), (-0.12, -0.12, 0.15))):
        self.mass = float(backpack_mass_kg)
        self.levers = np.asarray(lever_arms_m, dtype=float)

    def wrenches(self, specific_force_body: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(forces (3, 3) N, torques (3, 3) Nm), one row per sensor."""
        f = np.tile(self.mass / 3.0 * specific_force_body, (3, 1))
        return f, np.cross(self.levers, f)


class ShankImuModel:
    """An IMU strapped to one shank (the gyroscope the gait-phase node can fall back on).

    Sagittal two-link leg hanging from the hip (which moves like the pelvis model's centre of
    mass): thigh angle from vertical = hip flexion, shank angle theta_s = hip - knee (> 0 = foot
    ahead of the knee); segment lengths 0.245 H and 0.246 H (Winter's anthropometric table), the
    IMU 60 % of the way down the shank. IMU frame: z along the shank toward the knee, x forward,
    y to the left, so pitch = -theta_s and gyro_y = -d theta_s / dt (negative while the shank
    swings forward). Angular accelerations are central differences of the wearer's analytic
    velocities (h = 1 ms).
    """

    def __init__(self, profile: SubjectProfile, side: str = "left", position_on_shank: float = 0.6):
        if side not in LEGS:
            raise ValueError(f"shank IMU side must be 'left' or 'right', got {side!r}")
        self.profile = profile
        self.leg = side
        self.thigh = 0.245 * profile.height_m
        self.d = position_on_shank * 0.246 * profile.height_m
        self.h = 1e-3

    def state(self, wearer, t: float, pelvis: ImuState) -> ImuState:
        i = 2 * LEGS.index(self.leg)                   # the leg's hip in JOINTS order
        now, before, after = wearer.state(t), wearer.state(t - self.h), wearer.state(t + self.h)
        th_t, th_s = now.position[i], now.position[i] - now.position[i + 1]
        w_t, w_s = now.velocity[i], now.velocity[i] - now.velocity[i + 1]
        acc_t = (after.velocity[i] - before.velocity[i]) / (2 * self.h)
        acc_s = acc_t - (after.velocity[i + 1] - before.velocity[i + 1]) / (2 * self.h)

        def seg(length, th, w, al):  # acceleration of a point on a segment hanging at angle th
            return length * np.array([al * math.cos(th) - w * w * math.sin(th), 0.0, al * math.sin(th) + w * w * math.cos(th)])

        acc = pelvis.com_acc_world + seg(self.thigh, th_t, w_t, acc_t) + seg(self.d, th_s, w_s, acc_s)
        pitch = -th_s
        rot = rotation_from_euler(0.0, pitch, 0.0)
        f_body = rot.T @ (acc + np.array([0.0, 0.0, GRAVITY]))
        return ImuState(specific_force=f_body, angular_rate=np.array([0.0, -w_s, 0.0]),
                        quaternion=quaternion_from_euler(0.0, pitch, 0.0), com_acc_world=pelvis.com_acc_world,
                        euler=np.array([0.0, pitch, 0.0]))
