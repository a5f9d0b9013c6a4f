"""The simulated HEXO: joint coupling to the wearer, sensors, and the ARM panel's safety states.

Coupling, per joint, as two springs in series: the exoskeleton's drive pulls the joint toward
its reference r with stiffness K, the wearer's limb toward the wearer's own angle q_w. With
alpha = K / (K + K_human) the joint settles at

    q = q_w + alpha (r - q_w)           (assist mode, alpha = assist_fraction)
    q = q_w                             (zero-force mode: alpha = 0, the wearer walks freely)

and the joint torque sensor reads the interaction torque tau = K (r - q) + D (r_dot - q_dot):
in zero-force mode the torque the reference mismatch WOULD cause if the drive followed it (the
human-robot interaction resistance the paper wants small). Without a live reference (never received,
timed out, safe stop, fault, motors off) the drive is passive: tau = 0, q = q_w.

Safety states (EXO_STATUS.mode value table): INIT -> ZERO_FORCE | ASSIST; a safe-stop command
(any reason but NONE) -> SAFE_STOP, motors off, latched until `operator_reset()` (the DBC says
the ARM leaves SAFE_STOP only by its own operator procedure); `inject_fault()` -> FAULT.
Like the bridge, the drives never resume on their own after ANY stop: commands missing for
command_timeout_s after they had been flowing -> COMMAND_TIMEOUT (counted in command_timeouts,
fault latched) AND SAFE_STOP, latched until `operator_reset()`; commands arriving afterwards are
ignored. Rejected command frames (sim_core decides: CRC/DLC -> COMMAND_CRC, outside the joint
limits -> JOINT_LIMIT, a frozen or jumping sequence counter -> COMMAND_COUNTER) raise transient
faults reported in EXO_FAULT and are never applied; if only rejected frames arrive, the command
timeout stops the drives.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

N_JOINTS = 4

# EXO_STATUS.mode values and EXO_FAULT.fault_code values; sim_core checks them against the DBC's
# value tables at start-up so the two cannot drift apart.
MODES = {"INIT": 0, "ZERO_FORCE": 1, "ASSIST": 2, "SAFE_STOP": 3, "FAULT": 4}
FAULTS = {"NONE": 0, "OVERCURRENT": 1, "ENCODER_FAULT": 2, "TORQUE_SENSOR_FAULT": 3, "JOINT_LIMIT": 4,
          "COMMAND_TIMEOUT": 5, "COMMAND_CRC": 6, "OVERTEMPERATURE": 7, "UNDERVOLTAGE": 8, "EMERGENCY_BUTTON": 9,
          "COMMAND_COUNTER": 10}
CMD_TRACK, CMD_HOLD, CMD_LIMITED = 0, 1, 2
#: How long a transient command fault stays reported after its last occurrence (s).
TRANSIENT_FAULT_S = 0.5


def _vec4(value, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(N_JOINTS, float(arr))
    if arr.shape != (N_JOINTS,):
        raise ValueError(f"exoskeleton.{name}: need a number or 4 values (LH, LK, RH, RK), got {value!r}")
    return arr


@dataclass
class ExoParams:
    stiffness: np.ndarray = field(default_factory=lambda: np.array([60.0, 45.0, 60.0, 45.0]))  # Nm/rad
    damping: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.6, 1.0, 0.6]))         # Nm s/rad
    assist_fraction: float = 0.3
    gear_ratio: np.ndarray = field(default_factory=lambda: np.array([100.0, 80.0, 100.0, 80.0]))
    encoder_counts_per_rev: int = 4096
    command_timeout_s: float = 0.05
    init_duration_s: float = 0.1
    battery_voltage_v: float = 48.0
    temperature_c: float = 35.0
    noise: dict = field(default_factory=lambda: {
        "encoder_velocity_rad_s": 0.005, "torque_nm": 0.15, "torque_bias_nm": 0.05, "imu_acc_m_s2": 0.03,
        "imu_gyro_rad_s": 0.003, "fts_force_n": 0.5, "fts_torque_nm": 0.02, "shoe_n": 2.0,
        "shoe_gain_cv": 0.05, "shoe_offset_n": 3.0})

    @classmethod
    def from_config(cls, cfg: dict | None) -> "ExoParams":
        cfg = dict(cfg or {})
        p = cls()
        keys = {"stiffness_nm_per_rad": "stiffness", "damping_nms_per_rad": "damping", "gear_ratio": "gear_ratio"}
        for k, attr in keys.items():
            if k in cfg:
                setattr(p, attr, _vec4(cfg.pop(k), k))
        for k in ("assist_fraction", "command_timeout_s", "init_duration_s", "battery_voltage_v", "temperature_c"):
            if k in cfg:
                setattr(p, k, float(cfg.pop(k)))
        if "encoder_counts_per_rev" in cfg:
            p.encoder_counts_per_rev = int(cfg.pop("encoder_counts_per_rev"))
        if "noise" in cfg:
            extra = set(cfg["noise"]) - set(p.noise)
            if extra:
                raise ValueError(f"exoskeleton.noise: unknown key(s) {sorted(extra)}; known {sorted(p.noise)}")
            p.noise = {**p.noise, **{k: float(v) for k, v in cfg.pop("noise").items()}}
        if cfg:
            raise ValueError(f"exoskeleton: unknown key(s) {sorted(cfg)}")
        if not 0.0 <= p.assist_fraction < 1.0:
            raise ValueError(f"exoskeleton.assist_fraction must be in [0, 1), got {p.assist_fraction}")
        return p

    @property
    def encoder_resolution(self) -> np.ndarray:
        """Joint-side angle of one encoder count (rad)."""
        return 2.0 * math.pi / (self.encoder_counts_per_rev * self.gear_ratio)


@dataclass
class JointOutput:
    """What the drives do and measure this sample (arrays in LH, LK, RH, RK order)."""

    position: np.ndarray          # actual joint angle (rad)
    velocity: np.ndarray          # rad/s
    torque: np.ndarray            # true interaction torque (Nm)
    reference: np.ndarray         # reference being tracked, NaN when none (rad)
    reference_velocity: np.ndarray
    measured_position: np.ndarray  # encoder reading (count-quantized)
    measured_velocity: np.ndarray
    measured_torque: np.ndarray
    enabled: np.ndarray           # bool, drive powered and tracking allowed
    fault: np.ndarray             # bool, a fault is active on this joint


class Exoskeleton:
    def __init__(self, params: ExoParams | None = None, mode: str = "zero_force",
                 rng: np.random.Generator | None = None, noise_scale: float = 1.0):
        if mode not in ("zero_force", "assist"):
            raise ValueError(f"mode must be 'zero_force' or 'assist', got {mode!r}")
        self.params = params or ExoParams()
        self.run_mode = MODES["ZERO_FORCE"] if mode == "zero_force" else MODES["ASSIST"]
        self.state = MODES["INIT"]
        self.rng = rng or np.random.default_rng(0)
        self.noise_scale = float(noise_scale)
        self.safe_stop_reason = 0
        self.command_timeouts = 0
        self._ref = np.full(N_JOINTS, np.nan)
        self._ref_vel = np.zeros(N_JOINTS)
        self._cmd_mode = np.zeros(N_JOINTS, int)
        self._t_cmd = np.full(N_JOINTS, -math.inf)
        self._hold = np.full(N_JOINTS, np.nan)
        self._timed_out = np.zeros(N_JOINTS, bool)
        self._faults: dict[tuple[int, int], float] = {}  # (code, joint) -> active until (s); inf = latched
        self._last_q = np.zeros(N_JOINTS)
        n = self.params.noise
        self._torque_bias = self.noise_scale * n["torque_bias_nm"] * self.rng.standard_normal(N_JOINTS)
        self.commands_received = 0
        self.commands_rejected = 0

    # -- inputs -------------------------------------------------------------------------------
    def command(self, joint: int, position: float, velocity: float, mode: int, t: float) -> None:
        """A decoded, valid command frame for `joint` (0..3) received at time t."""
        self.commands_received += 1
        if mode == CMD_HOLD:
            if self._cmd_mode[joint] != CMD_HOLD or math.isnan(self._hold[joint]):
                self._hold[joint] = self._last_q[joint]
        else:
            self._hold[joint] = np.nan
        self._ref[joint], self._ref_vel[joint] = position, velocity
        self._cmd_mode[joint] = mode
        self._t_cmd[joint] = t
        self._timed_out[joint] = False

    def reject_command(self, joint: int | None, fault_code: str, t: float) -> None:
        """A command frame that could not be used (bad CRC/DLC, out of range)."""
        self.commands_rejected += 1
        self._faults[(FAULTS[fault_code], 255 if joint is None else joint)] = t + TRANSIENT_FAULT_S

    def safe_stop(self, reason: int, t: float) -> None:
        if reason == 0:  # NONE: a keep-alive / cleared condition, not a stop request
            return
        self.state = MODES["SAFE_STOP"]
        self.safe_stop_reason = int(reason)

    def inject_fault(self, code: str, joint: int = 255, latched: bool = True, t: float = 0.0) -> None:
        """Test hook: raise a hardware fault (latched -> FAULT state, motors off)."""
        self._faults[(FAULTS[code], joint)] = math.inf if latched else t + TRANSIENT_FAULT_S
        if latched:
            self.state = MODES["FAULT"]

    def operator_reset(self) -> None:
        """The operator procedure on the ARM panel: clears SAFE_STOP/FAULT and latched faults."""
        self._faults = {k: v for k, v in self._faults.items() if math.isfinite(v)}
        self.safe_stop_reason = 0
        self.state = self.run_mode
        self._ref[:] = np.nan
        self._t_cmd[:] = -math.inf
        self._timed_out[:] = False

    # -- outputs ------------------------------------------------------------------------------
    def active_faults(self, t: float) -> list[tuple[int, int]]:
        """[(fault_code, joint)] active at t, most severe (latched) first."""
        self._faults = {k: v for k, v in self._faults.items() if v > t}
        return sorted(self._faults, key=lambda k: (math.isfinite(self._faults[k]), k))

    def step(self, t: float, wearer_position: np.ndarray, wearer_velocity: np.ndarray) -> JointOutput:
        p, n, s = self.params, self.params.noise, self.noise_scale
        if self.state == MODES["INIT"] and t >= p.init_duration_s:
            self.state = self.run_mode
        powered = self.state in (MODES["ZERO_FORCE"], MODES["ASSIST"])

        # Reference timeouts (only after references had been flowing).
        had_ref = np.isfinite(self._t_cmd)
        stale = had_ref & (t - self._t_cmd > p.command_timeout_s)
        timed_out = np.flatnonzero(stale & ~self._timed_out & powered)
        for j in timed_out:
            self.command_timeouts = min(255, self.command_timeouts + 1)
            self._faults[(FAULTS["COMMAND_TIMEOUT"], int(j))] = math.inf   # cleared by operator_reset only
        if timed_out.size:  # latched: the drives stay off until the operator resets them
            self.state = MODES["SAFE_STOP"]
            self.safe_stop_reason = 255
            powered = False
        self._timed_out = stale

        ref = np.where(np.isnan(self._hold), self._ref, self._hold)
        ref_vel = np.where(np.isnan(self._hold), self._ref_vel, 0.0)
        live = powered & had_ref & ~stale & np.isfinite(ref)
        alpha = p.assist_fraction if self.state == MODES["ASSIST"] else 0.0
        q = np.where(live, wearer_position + alpha * (ref - wearer_position), wearer_position)
        qd = np.where(live, wearer_velocity + alpha * (ref_vel - wearer_velocity), wearer_velocity)
        tau = np.where(live, p.stiffness * (ref - q) + p.damping * (ref_vel - qd), 0.0)
        self._last_q = q

        res = p.encoder_resolution
        meas_q = np.round(q / res) * res
        meas_qd = qd + s * n["encoder_velocity_rad_s"] * self.rng.standard_normal(N_JOINTS)
        meas_tau = tau + self._torque_bias + s * n["torque_nm"] * self.rng.standard_normal(N_JOINTS)
        faults = np.zeros(N_JOINTS, bool)
        for code, joint in self.active_faults(t):
            if joint < N_JOINTS:
                faults[joint] = True
            elif math.isinf(self._faults[(code, joint)]):
                faults[:] = True
        return JointOutput(position=q, velocity=qd, torque=tau,
                           reference=np.where(live, ref, np.nan), reference_velocity=np.where(live, ref_vel, np.nan),
                           measured_position=meas_q, measured_velocity=meas_qd, measured_torque=meas_tau,
                           enabled=np.full(N_JOINTS, powered), fault=faults)
