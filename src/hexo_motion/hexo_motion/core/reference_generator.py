"""The reference the motors follow: ProMP mean at each leg's phase, made continuous and safe.

Per joint j of leg l:   q_j(t)  = phi(z_l(t))^T w_j            (paper Eq. 1)
                        dq_j/dt = dphi/dz(z_l)^T w_j * dz_l/dt  (velocity = dPhi/dz * phase rate)
                        sigma_j = sqrt(phi^T Sigma_jj phi)      (the +-sigma band, Eq. 7)

Continuity. Two things make the raw formula jump at a heel strike: the phase re-anchors to 0
(the previous cycle rarely ends exactly at z = 1), and new weights from the adapter are adopted
there. Both are handled by ONE mechanism: at the heel strike we record the offset between the last
emitted reference and the new one (position, and velocity expressed per unit phase) and fade it out
over `blend_phase` of the new cycle:

    q(z) = q_new(z) + (dq + dv * x) * (1 - s(x / blend_phase)),  x = z - z0,  s(u) = 3u^2 - 2u^3

s(0) = s'(0) = 0 and s(1) = 1, s'(1) = 0, so position and velocity are continuous at the heel
strike and at the end of the blend. The same blend is used when a held reference resumes.

Safety (always on): adopted weights are pulled into the trust region (Mahalanobis distance from
the learned mean <= trust_radius * sqrt(D), D = the leg's weight count: a draw from the learned
distribution itself lies at about sqrt(D), the simulator's wearers unlike the training set at
2-3 sqrt(D), runaway or adversarial weights at hundreds; a fixed radius like 3 would forbid
adapting to anyone new in a 20-dimensional weight space); stale or invalid phase input
holds the last safe position with zero velocity (status HOLD); joint limits clamp what is emitted
(status LIMITED). Every intervention is counted in `counters`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .basis import VonMisesBasis
from .safety import JointLimits, TrustRegion

STATUS_OK, STATUS_HOLD, STATUS_LIMITED = 0, 1, 2


def smoothstep(x: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """(s, ds/dx) of the C1 ramp 3x^2 - 2x^3 on [0, 1], constant outside."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x)


@dataclass
class Reference:
    """One reference sample for all joints (arrays in the generator's joint order)."""

    stamp: float
    position: np.ndarray
    velocity: np.ndarray
    sigma: np.ndarray
    status: int
    limited: np.ndarray          # per joint: clamped by the joint limits this sample
    phase: dict[str, float]


@dataclass
class _LegState:
    joints: np.ndarray                      # indices of this leg's joints
    weights: np.ndarray                     # (len(joints), N) weights in use
    pending: np.ndarray | None = None       # adopted at the next heel strike (or early in this cycle)
    adopted_this_cycle: bool = False
    pending_version: int = -1
    version: int = 0
    phase: float = 0.0
    rate: float = 0.0
    stamp: float = -np.inf
    valid: bool = False
    seen_valid: bool = False
    held: bool = False
    blend_dq: np.ndarray | None = None      # offset per joint (rad)
    blend_dv: np.ndarray | None = None      # offset slope per joint (rad per unit phase)
    blend_z0: float = 0.0                   # phase where the blend started


@dataclass
class ReferenceGenerator:
    """Turns each leg's phase into the 4-joint reference, with hand-over, hold and limits."""

    joint_names: list[str]
    joint_legs: dict[str, str]
    basis: VonMisesBasis
    mean_weights: np.ndarray                # (J*N,) learned mean, stacked joint by joint
    weight_covariance: np.ndarray           # (J*N, J*N) learned covariance (sigma band, trust region)
    limits: JointLimits
    trust_radius: float = 5.0               # trust region per leg: Mahalanobis <= trust_radius * sqrt(D)
    blend_phase: float = 0.1
    adopt_window: float = 0.15              # weights arriving before this phase are adopted now
    stale_timeout: float = 0.1              # s without a phase update -> hold
    counters: dict[str, int] = field(default_factory=dict)

    def __post_init__(self):
        n, J = self.basis.num_basis, len(self.joint_names)
        self.mean_weights = np.asarray(self.mean_weights, dtype=float).reshape(-1)
        if self.mean_weights.size != J * n:
            raise ValueError(f"mean weights have {self.mean_weights.size} entries, expected {J * n} = {J} joints x {n} basis")
        if list(self.limits.joint_names) != list(self.joint_names):
            raise ValueError(f"joint limits are for {self.limits.joint_names}, generator joints are {self.joint_names}")
        unknown = [j for j in self.joint_names if j not in self.joint_legs]
        if unknown:
            raise ValueError(f"no leg assigned to joints {unknown}")
        if not 0.0 < self.blend_phase < 1.0:
            raise ValueError(f"blend_phase must be in (0, 1), got {self.blend_phase}")
        cov = np.asarray(self.weight_covariance, dtype=float)
        W = self.mean_weights.reshape(J, n)
        self._cov_blocks = np.stack([cov[j * n:(j + 1) * n, j * n:(j + 1) * n] for j in range(J)])
        self.legs: dict[str, _LegState] = {}
        self.trust: dict[str, TrustRegion] = {}
        for leg in sorted(set(self.joint_legs[j] for j in self.joint_names)):
            idx = np.array([i for i, j in enumerate(self.joint_names) if self.joint_legs[j] == leg])
            self.legs[leg] = _LegState(joints=idx, weights=W[idx].copy())
            flat = (idx[:, None] * n + np.arange(n)).reshape(-1)
            self.trust[leg] = TrustRegion(self.mean_weights[flat], cov[np.ix_(flat, flat)],
                                          self.trust_radius * np.sqrt(flat.size))
        for key in ("heel_strikes", "weights_adopted", "weights_rejected", "trust_projections",
                    "stale_holds", "limited_samples"):
            self.counters.setdefault(key, 0)
        self._last_position = None
        self._last_velocity = None
        self._last_stamp = 0.0

    # ----------------------------------------------------------------- inputs
    def leg_weight_size(self, leg: str) -> int:
        return self.legs[leg].joints.size * self.basis.num_basis

    def set_weights(self, leg: str, weights: np.ndarray, version: int = 0) -> tuple[bool, str, float]:
        """Queue new weights for `leg` (its joints' blocks, stacked).

        They are adopted at the leg's next heel strike, or at once (blended) if they arrive within
        the first `adopt_window` of a cycle: weights computed from the cycle that ended at this
        heel strike reach us a few ms after it, and waiting a whole cycle for them would delay
        every adaptation by one step. Weights never switch later in a cycle (mid-swing).

        Returns (accepted, reason, trust distance before projection)."""
        if leg not in self.legs:
            self.counters["weights_rejected"] += 1
            return False, f"unknown leg {leg!r}", float("nan")
        weights = np.asarray(weights, dtype=float).reshape(-1)
        if weights.size != self.leg_weight_size(leg):
            self.counters["weights_rejected"] += 1
            return False, f"{weights.size} weights for leg {leg}, expected {self.leg_weight_size(leg)}", float("nan")
        if not np.all(np.isfinite(weights)):
            self.counters["weights_rejected"] += 1
            return False, "weights contain NaN or infinity", float("nan")
        projected, distance, clipped = self.trust[leg].project(weights)
        if clipped:
            self.counters["trust_projections"] += 1
        state = self.legs[leg]
        state.pending = projected.reshape(state.joints.size, self.basis.num_basis)
        state.pending_version = version
        return True, "projected into trust region" if clipped else "ok", distance

    def set_phase(self, leg: str, phase: float, rate: float, stamp: float, valid: bool = True) -> None:
        """Feed one gait-phase sample. A drop of the phase marks this leg's heel strike."""
        state = self.legs[leg]
        # rate 0 is valid: the phase is held at its maximum waiting for a late heel strike.
        good = bool(valid) and np.isfinite(phase) and np.isfinite(rate) and rate >= 0 and 0.0 <= phase < 1.0
        if not good:
            state.valid = False
            state.stamp = stamp
            return
        heel_strike = state.seen_valid and phase < state.phase - 0.5
        resumed = state.held
        state.phase, state.rate, state.stamp, state.valid = float(phase), float(rate), stamp, True
        state.seen_valid = True
        adopt = False
        if heel_strike:
            self.counters["heel_strikes"] += 1
            state.adopted_this_cycle = False
            adopt = state.pending is not None
        elif state.pending is not None and not state.adopted_this_cycle and state.phase <= self.adopt_window:
            adopt = True
        if adopt:
            state.weights, state.pending = state.pending, None
            state.version = state.pending_version
            state.adopted_this_cycle = True
            self.counters["weights_adopted"] += 1
        if (heel_strike or resumed or adopt) and self._last_position is not None:
            self._start_blend(state)
        state.held = False

    # ----------------------------------------------------------------- output
    def _raw(self, state: _LegState, z: float):
        phi, dphi = self.basis.values_and_derivatives(np.array(z))
        q = state.weights @ phi
        dq_dz = state.weights @ dphi
        var = np.einsum("i,jik,k->j", phi, self._cov_blocks[state.joints], phi)
        return q, dq_dz, np.sqrt(np.maximum(var, 0.0))

    def _start_blend(self, state: _LegState) -> None:
        q, dq_dz, _ = self._raw(state, state.phase)
        # Where the last emitted reference would be now: continuity in time, not in samples.
        last_v = self._last_velocity[state.joints]
        last_q = self._last_position[state.joints] + last_v * max(0.0, state.stamp - self._last_stamp)
        state.blend_dq = last_q - q
        state.blend_dv = last_v / state.rate - dq_dz if state.rate > 0 else np.zeros_like(dq_dz)
        state.blend_z0 = state.phase

    def reference(self, now: float) -> Reference | None:
        """The reference at time `now`, or None before every leg has had a valid phase."""
        if not all(s.seen_valid for s in self.legs.values()):
            return None
        J = len(self.joint_names)
        pos, vel, sig = np.zeros(J), np.zeros(J), np.zeros(J)
        status = STATUS_OK
        for leg, state in self.legs.items():
            fresh = state.valid and (now - state.stamp) <= self.stale_timeout
            if not fresh:
                if not state.held:
                    self.counters["stale_holds"] += 1
                    state.held = True
                pos[state.joints] = self._last_position[state.joints] if self._last_position is not None else self._raw(state, state.phase)[0]
                vel[state.joints] = 0.0
                sig[state.joints] = self._raw(state, state.phase)[2]
                status = STATUS_HOLD
                continue
            z = min(state.phase + state.rate * max(0.0, now - state.stamp), np.nextafter(1.0, 0.0))
            q, dq_dz, sigma = self._raw(state, z)
            if state.blend_dq is not None:
                x = max(0.0, z - state.blend_z0)
                s, ds = smoothstep(x / self.blend_phase)
                if s >= 1.0:
                    state.blend_dq = state.blend_dv = None
                else:
                    off = state.blend_dq + state.blend_dv * x
                    q = q + off * (1.0 - s)
                    dq_dz = dq_dz + state.blend_dv * (1.0 - s) - off * ds / self.blend_phase
            pos[state.joints] = q
            vel[state.joints] = dq_dz * state.rate
            sig[state.joints] = sigma
        pos_c, vel_c, limited = self.limits.clamp(pos, vel)
        if limited.any():
            self.counters["limited_samples"] += 1
            status = max(status, STATUS_LIMITED) if status != STATUS_HOLD else status
        self._last_position, self._last_velocity, self._last_stamp = pos_c, vel_c, now
        return Reference(now, pos_c, vel_c, sig, status, limited, {l: s.phase for l, s in self.legs.items()})
