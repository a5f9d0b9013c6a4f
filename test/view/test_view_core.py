"""operator_view.core: the page's state from messages (no rclpy: messages are SimpleNamespaces)."""
from __future__ import annotations

import json
import math
from types import SimpleNamespace as NS

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hexo_motion.operator_view.core import (ADOPT_WINDOW, JOINTS, STATUS_STALE, TOPICS, ViewCore)

T = 1.1      # cycle duration of the synthetic walk (s)


def phase_msg(leg, z, cycle, valid=True):
    return NS(leg=leg, phase=z, phase_rate=1 / T, cycle_duration=T, cycle_index=cycle, in_stance=z < 0.6,
              valid=valid, source="force")


def status_msg(mode=2, safe=False, reason="", fault=""):
    return NS(mode=mode, mode_name={1: "ZERO_FORCE", 2: "ASSIST", 3: "SAFE_STOP", 4: "FAULT"}.get(mode, "INIT"),
              safe_stop_active=safe, safe_stop_reason=reason, fault_name=fault, fault_joint="left_knee" if fault else "",
              joint_names=list(JOINTS), joint_enabled=[True] * 4, joint_fault=[False] * 4, battery_voltage=48.0,
              temperature=31.0, command_timeouts=0, heartbeat_age=0.02)


def command_msg(mode=0):
    return NS(mode=mode, envelope_limited=[False, True, False, False])


def diag(name, level, message, values):
    return NS(status=[NS(name=name, level=bytes([level]), message=message,
                         values=[NS(key=k, value=str(v)) for k, v in values.items()])])


def q_true(j, z):
    """The synthetic joint angle of joint index j at phase z (independent of the core)."""
    return 0.2 * (j + 1) * math.sin(2 * math.pi * z) + 0.05 * j


def walk(core, seconds, dt=0.002, start=0.0, offset=0.01):
    """Feed a walk: both legs' phase (right half a cycle later), measured = q_true + offset, reference = q_true."""
    t = start
    while t < start + seconds - 1e-12:
        zs = {}
        for leg, shift in (("left", 0.0), ("right", 0.5)):
            u = t / T + shift
            zs[leg] = u % 1.0
            core.feed("phase", phase_msg(leg, zs[leg], int(u)), t)
        zj = [zs["left"], zs["left"], zs["right"], zs["right"]]
        core.feed("joint_state", NS(name=list(JOINTS), position=[q_true(j, zj[j]) + offset for j in range(4)]), t)
        core.feed("reference", NS(joint_names=list(JOINTS), position=[q_true(j, zj[j]) for j in range(4)],
                                  position_sigma=[0.01 * (j + 1) for j in range(4)], status=0), t)
        t += dt
    return t


def test_bins_hold_the_current_cycle_over_phase():
    core = ViewCore(bins=100)
    t = walk(core, 3.0)
    snap = core.snapshot(t)
    json.dumps(snap, allow_nan=False)                     # JSON, no NaN
    x = np.array(snap["x"])
    assert np.allclose(x, (np.arange(100) + 0.5) / 100)
    z_now = (t - 0.002) / T % 1.0
    for j, name in enumerate(JOINTS):
        J = snap["joints"][name]
        zl = z_now if name.startswith("left") else (z_now + 0.5) % 1.0
        meas = np.array([np.nan if v is None else v for v in J["measured"]])
        filled = np.flatnonzero(np.isfinite(meas))
        # the current cycle only: bins from phase 0 up to the leg's present phase
        assert filled.max() == min(int(zl * 100), 99)
        assert filled.size == filled.max() + 1
        # last value per bin: the sample at the bin's end (within one 2 ms sample of phase)
        for b in filled[:-1]:
            z_last = (b + 1) / 100
            assert abs(meas[b] - (q_true(j, z_last) + 0.01)) < 0.2 * (j + 1) * 2 * math.pi * (0.002 / T) + 2e-3
        prev = np.array([np.nan if v is None else v for v in J["measured_prev"]])
        assert np.isfinite(prev).all()                    # the whole previous cycle
        # reference band without a model: reference +- 2 sigma of the references
        ref = np.array([np.nan if v is None else v for v in J["reference"]])
        lo = np.array([np.nan if v is None else v for v in J["band_lo"]])
        assert J["band_source"] == "reference_sigma"
        assert np.allclose(lo[filled], ref[filled] - 2 * 0.01 * (j + 1), atol=2e-3)
        assert J["last_error"] == pytest.approx(0.01, abs=1e-3)
        assert J["measured_points"] == filled.size


def test_heel_strikes_and_phase_strip():
    core = ViewCore(strip_seconds=6.0, strip_rate=50.0)
    t = 0.0
    for k in range(8):
        core.feed("gait_event", NS(leg="left", type=0, event_time=NS(sec=k, nanosec=0), accepted=k != 3,
                                   reason="refractory" if k == 3 else "", cycle_valid=True, cycle_duration=T,
                                   cycle_index=k, source="force"), t + k * T)
    core.feed("gait_event", NS(leg="left", type=1, event_time=NS(sec=0, nanosec=0), accepted=True, reason="",
                               cycle_valid=False, cycle_duration=0.0, cycle_index=0, source="force"), 7.8)
    t = walk(core, 8.0)
    snap = core.snapshot(8.0)
    L = snap["legs"]["left"]
    hs = L["heel_strikes"]
    assert [h["cycle_index"] for h in hs] == [7, 6, 5, 4, 3, 2, 1, 0]      # newest first
    assert [h["accepted"] for h in hs].count(False) == 1 and hs[4]["reason"] == "refractory"
    assert hs[0]["ago"] == pytest.approx(8.0 - 7 * T, abs=1e-6)
    # strip: accepted strikes within the last 6 s, relative times
    expected = [k * T - 8.0 for k in range(8) if k != 3 and k * T >= 2.0]
    assert L["strikes_t"] == pytest.approx(expected, abs=1e-3)
    assert -6.0 <= min(L["strip_t"]) and max(L["strip_t"]) <= 0.0
    assert len(L["strip_t"]) == pytest.approx(6.0 * 50, rel=0.05)
    assert L["cycle_index"] == int((t - 0.002) / T)


def test_convergence_curve_per_leg():
    core = ViewCore()
    for k in range(1, 6):
        for leg in ("left", "right"):
            core.feed("adaptation", NS(leg=leg, update_index=k, cycle_index=k + 1, total_cost_before=0.1 / k,
                                       total_cost_after=0.08 / k, converged=k == 5, trust_distance=2.0,
                                       cost_mode="tracking"), float(k))
    snap = core.snapshot(5.0)
    a = snap["adaptation"]["left"]
    assert a["update"] == [1, 2, 3, 4, 5]
    assert a["before"] == pytest.approx([0.1 / k for k in range(1, 6)], abs=1e-5)
    assert a["after"] == pytest.approx([0.08 / k for k in range(1, 6)], abs=1e-5)
    assert a["last"]["converged"] is True
    # at an earlier instant (the bag view), later updates are not shown yet
    assert core.snapshot(2.5)["adaptation"]["right"]["update"] == [1, 2]


def small_model(seed=0):
    from hexo_motion.core.promp import ProMP
    rng = np.random.default_rng(seed)
    n = 8
    a = rng.normal(size=(4 * n, 4 * n)) * 0.05
    return ProMP(JOINTS, num_basis=n, mean_w=rng.normal(size=4 * n) * 0.3, cov_w=a @ a.T + 1e-4 * np.eye(4 * n))


def band_reference(model, z, weights_row, joint):
    """mean +- 2 sigma at z from the von Mises formula directly (paper Eq. 5-7, no observation noise)."""
    n, h = model.num_basis, model.basis.width
    c = np.arange(n) / n
    b = np.exp(np.cos(2 * np.pi * (z[:, None] - c)) / h)
    phi = b / b.sum(axis=1, keepdims=True)
    k = list(model.joint_names).index(joint)
    S = model.cov_w[k * n:(k + 1) * n, k * n:(k + 1) * n]
    mean = phi @ weights_row
    sig = np.sqrt(np.einsum("tn,nm,tm->t", phi, S, phi))
    return mean - 2 * sig, mean + 2 * sig


def test_promp_band_and_weights_adopted_at_the_next_heel_strike():
    model = small_model()
    core = ViewCore(model=model, bins=50)
    x = (np.arange(50) + 0.5) / 50
    n = model.num_basis
    t = walk(core, 0.5)                                   # left leg at phase ~0.45
    snap = core.snapshot(t)
    for k, name in enumerate(JOINTS):
        lo, hi = band_reference(model, x, model.mean_w[k * n:(k + 1) * n], name)
        assert snap["joints"][name]["band_source"] == "promp"
        assert snap["joints"][name]["band_lo"] == pytest.approx(lo.tolist(), abs=1e-3)
        assert snap["joints"][name]["band_hi"] == pytest.approx(hi.tolist(), abs=1e-3)
    new = np.linspace(-0.5, 0.5, 2 * n)
    core.feed("weights", NS(leg="left", joint_names=["left_hip", "left_knee"], num_basis=n, mean=new.tolist(),
                            version=7, covariance=[]), t)
    snap = core.snapshot(t)
    assert snap["legs"]["left"]["pending_version"] == 7 and snap["legs"]["left"]["weights_version"] == 0
    assert snap["joints"]["left_hip"]["band_lo"] == pytest.approx(
        band_reference(model, x, model.mean_w[:n], "left_hip")[0].tolist(), abs=1e-3)
    t = walk(core, 0.75, start=t)                        # past the left heel strike at 1.1 s
    snap = core.snapshot(t)
    assert snap["legs"]["left"]["weights_version"] == 7 and snap["legs"]["left"]["pending_version"] == -1
    assert snap["joints"]["left_knee"]["band_hi"] == pytest.approx(
        band_reference(model, x, new[n:], "left_knee")[1].tolist(), abs=1e-3)
    # the right leg keeps the model's weights
    assert snap["joints"]["right_hip"]["band_lo"] == pytest.approx(
        band_reference(model, x, model.mean_w[2 * n:3 * n], "right_hip")[0].tolist(), abs=1e-3)


def test_weights_early_in_a_cycle_are_adopted_at_once():
    model = small_model(1)
    core = ViewCore(model=model)
    n = model.num_basis
    t = walk(core, T + 0.05)                             # left phase ~0.045 <= ADOPT_WINDOW
    assert (t / T) % 1.0 < ADOPT_WINDOW
    core.feed("weights", NS(leg="left", joint_names=["left_hip", "left_knee"], num_basis=n, mean=[0.0] * 2 * n,
                            version=3, covariance=[]), t)
    assert core.snapshot(t)["legs"]["left"]["weights_version"] == 3


@pytest.mark.parametrize("inputs, state, reason_part", [
    ([], "NO STATUS", "no /hexo/status"),
    ([("status", status_msg(), 0.0), ("command_sent", command_msg(), 0.0)], "ACTIVE", "TRACK"),
    ([("status", status_msg(), 0.0)], "WAITING", "no commands"),
    ([("status", status_msg(), 0.0), ("command_sent", command_msg(1), 0.0)], "HOLD", "HOLD frames"),
    ([("status", status_msg(), 0.0), ("command_sent", command_msg(), 0.0),
      ("reference", NS(joint_names=list(JOINTS), position=[0.1] * 4, position_sigma=[], status=1), 0.0)],
     "HOLD", "generator holds"),
    ([("status", status_msg(safe=True, reason="REFERENCE_TIMEOUT"), 0.0), ("command_sent", command_msg(), 0.0)],
     "SAFE STOP", "REFERENCE_TIMEOUT"),
    ([("status", status_msg(mode=4, fault="OVERCURRENT"), 0.0), ("command_sent", command_msg(), 0.0)],
     "SAFE STOP", "exoskeleton FAULT: OVERCURRENT (left_knee)"),
    ([("status", status_msg(mode=3), 0.0)], "SAFE STOP", "exoskeleton SAFE_STOP"),
])
def test_safety_state_table(inputs, state, reason_part):
    core = ViewCore()
    for kind, msg, t in inputs:
        assert core.feed(kind, msg, t)
    got, reason = core.safety_state(0.1)
    assert got == state and reason_part in reason


def test_safety_goes_stale_and_versions_count_changes():
    core = ViewCore()
    core.feed("status", status_msg(), 0.0)
    core.feed("command_sent", command_msg(), 0.0)
    v = core.safety_version
    assert core.safety_state(STATUS_STALE + 0.01)[0] == "NO STATUS"
    core.feed("status", status_msg(), 0.05)                 # same state: no new version
    assert core.safety_version == v
    core.feed("status", status_msg(safe=True, reason="SENSOR_STALE"), 0.1)
    assert core.safety_version == v + 1
    assert core.snapshot(0.1)["safety"]["state"] == "SAFE STOP"


def test_interlocks_and_rejected_commands_from_the_bridge_diagnostics():
    core = ViewCore()
    core.feed("status", status_msg(safe=True, reason="SENSOR_STALE"), 0.0)
    core.feed("diagnostics", diag("hexo_can_bridge: commands", 2, "safe stop: SENSOR_STALE (until an operator reset)",
                                  {"state": "SAFE_STOP", "safe_stop_detail": "left_knee encoder 12 ms old",
                                   "trips_SENSOR_STALE": 2, "trips_REFERENCE_TIMEOUT": 1, "trips_CLOCK_JUMP": 0,
                                   "invalid_references": 4, "invalid_out_of_limits": 4,
                                   "unauthenticated_references": 3, "unauthenticated_forged": 3,
                                   "operator_resets_refused": 1, "resets_refused_replayed": 1,
                                   "operator_resets": 2, "commands_sent": 1000}), 0.0)
    core.feed("diagnostics", diag("hexo_motion: promp_generator", 1, "ok", {"rejected": 5}), 0.0)
    s = core.snapshot(0.0)["safety"]
    assert s["reason"] == "SENSOR_STALE: left_knee encoder 12 ms old"
    assert s["interlock_trips"] == {"SENSOR_STALE": 2, "REFERENCE_TIMEOUT": 1, "CLOCK_JUMP": 0}
    assert s["rejected"] == {"invalid_references": 4, "unauthenticated_references": 3, "operator_resets_refused": 1,
                             "invalid_out_of_limits": 4, "unauthenticated_forged": 3, "resets_refused_replayed": 1,
                             "promp_generator.rejected": 5}
    assert [d["level"] for d in s["diagnostics"]] == ["ERROR", "WARN"]
    assert s["operator_resets"] == 2 and s["commands_sent"] == 1000


def test_bad_input_is_counted_never_raised():
    core = ViewCore()
    assert not core.feed("phase", phase_msg("middle", 0.5, 0), 0.0)
    assert not core.feed("phase", phase_msg("left", 1.5, 0), 0.0)
    assert not core.feed("phase", phase_msg("left", float("nan"), 0), 0.0)
    assert not core.feed("joint_state", NS(name=["left_hip"], position=[0.1, 0.2]), 0.0)
    assert not core.feed("reference", NS(joint_names=["left_hip"], position=[0.1], position_sigma=[1, 2], status=0), 0.0)
    assert not core.feed("adaptation", NS(leg="left", update_index=1, cycle_index=1, total_cost_before=float("inf"),
                                          total_cost_after=0.0, converged=False, trust_distance=0.0, cost_mode=""), 0.0)
    assert not core.feed("status", NS(), 0.0)               # missing fields
    assert not core.feed("nonsense", NS(), 0.0)
    assert not core.feed("status", status_msg(), float("nan"))
    assert dict(core.rejected) == {"phase_unknown_leg": 1, "phase_out_of_range": 2, "joint_state_length_mismatch": 1,
                                   "reference_length_mismatch": 1, "adaptation_not_finite": 1, "error_status": 1,
                                   "unknown_kind_nonsense": 1, "status_bad_time": 1}
    json.dumps(core.snapshot(0.0), allow_nan=False)


def test_constructor_refuses_bad_settings():
    with pytest.raises(ValueError, match="cannot tell the leg of joint 'hip'"):
        ViewCore(joint_names=["hip"])
    with pytest.raises(ValueError, match="bins"):
        ViewCore(bins=3)
    with pytest.raises(ValueError, match="lack"):
        ViewCore(joint_names=["left_hip", "left_ankle"], model=small_model())


values = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 10), st.none(), st.text(max_size=3))


@settings(max_examples=150, deadline=None)
@given(kind=st.sampled_from(sorted(TOPICS)), fields=st.dictionaries(
    st.sampled_from(["leg", "phase", "phase_rate", "cycle_index", "name", "position", "joint_names", "status", "mode",
                     "position_sigma", "valid", "type", "accepted", "total_cost_before", "total_cost_after",
                     "update_index", "safe_stop_active", "envelope_limited", "num_basis", "mean", "version"]),
    st.one_of(values, st.lists(values, max_size=5)), max_size=8), t=st.floats(-10, 10))
def test_fuzzed_messages_never_raise_and_the_snapshot_stays_json(kind, fields, t):
    core = ViewCore(model=None)
    walk(core, 0.02)
    core.feed(kind, NS(**fields), t)
    json.dumps(core.snapshot(0.02), allow_nan=False)


def test_core_server_and_bag_view_import_no_rclpy():
    import subprocess
    import sys
    code = ("import sys; import hexo_motion.operator_view.core, hexo_motion.operator_view.server, "
            "hexo_motion.operator_view.bag_view; print('rclpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_bag_session_checkpoints_stay_few_across_a_gap_in_bag_time():
    """A message stamped a year before the rest (a recorder on simulated time before the clock
    started) must not make a checkpoint per 2 s of the empty span between."""
    from types import SimpleNamespace

    from hexo_motion.operator_view.bag_view import BagSession
    events = [(0.0, "unknown_kind", SimpleNamespace())] + [(3.15e7 + k * 0.5, "unknown_kind", SimpleNamespace())
                                                             for k in range(20)]
    session = BagSession(events)
    assert len(session._checkpoints) < 20
