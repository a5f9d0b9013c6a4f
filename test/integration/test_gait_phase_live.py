"""The gait-phase node live on the simulated bus: heel strikes match the simulator's ground truth,
and the phase rate follows a mid-walk speed change within two cycles."""
from __future__ import annotations

import time

import numpy as np
import pytest

from .conftest import Listener, sim_host, start

pytestmark = pytest.mark.ros


def _t(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


@pytest.fixture(scope="module")
def speed_walk(domain_env, tmp_path_factory):
    from hexo_msgs.msg import GaitEvent, GaitPhase, SimGroundTruth
    logs = tmp_path_factory.mktemp("gait_live_logs")
    listener = Listener(domain_env, {"/hexo/gait_events": (GaitEvent, True), "/hexo/gait_phase": (GaitPhase, False),
                                     "/hexo/sim/ground_truth": (SimGroundTruth, True)})
    procs = [start(domain_env, logs, "hexo_motion", "gait_phase")]
    try:
        time.sleep(2.5)
        sim = sim_host(domain_env, logs, "new_speed_changes", seconds=28.0, seed=2, channel="hexo_speed")
        procs.append(sim)
        assert sim.wait(150) == 0, sim.log_tail()
        time.sleep(0.5)
        data = {k: listener.get(k) for k in listener.data}
    finally:
        for p in reversed(procs):
            p.stop()
        listener.close()
    return data


def _truth_strikes(gt, leg):
    """True heel-strike times of one leg (0 left, 1 right) from the ground-truth stream."""
    return np.unique([_t(m.last_heel_strike[leg]) for _, m in gt if _t(m.last_heel_strike[leg]) > 0])


def test_detected_heel_strikes_match_the_ground_truth(speed_walk):
    gt = speed_walk["/hexo/sim/ground_truth"]
    assert len(gt) > 1000
    for leg_i, leg in enumerate(("left", "right")):
        truth = _truth_strikes(gt, leg_i)
        truth = truth[truth >= _t(gt[0][1].header.stamp) + 0.1]
        found = np.array([_t(m.event_time) for _, m in speed_walk["/hexo/gait_events"]
                          if m.leg == leg and m.type == m.HEEL_STRIKE and m.accepted])
        errors = np.array([np.min(np.abs(found - t)) for t in truth])
        detected = errors < 0.1
        assert detected.mean() >= 0.9, f"{leg}: {detected.sum()}/{truth.size} strikes found"
        assert np.mean(errors[detected]) < 0.02, f"{leg}: MAE {np.mean(errors[detected]) * 1e3:.1f} ms"


def test_phase_rate_follows_a_speed_change_within_two_cycles(speed_walk):
    gt = speed_walk["/hexo/sim/ground_truth"]
    phases = [(_t(m.header.stamp), m.cycle_duration) for _, m in speed_walk["/hexo/gait_phase"]
              if m.leg == "left" and m.valid]
    pt = np.array([p[0] for p in phases])
    est = np.array([p[1] for p in phases])
    strikes = _truth_strikes(gt, 0)
    true_dur = np.diff(strikes)                      # the duration of each true cycle
    start = _t(gt[0][1].header.stamp)
    # The speed schedule of new_speed_changes ramps 1.2 -> 0.9 m/s between t = 8 and 10 s, and to
    # 1.3 m/s between 18 and 20 s (config/sim_subjects.yaml).
    checked = 0
    for ramp_end in (10.0, 20.0):
        after = np.flatnonzero(strikes[:-1] >= start + ramp_end)
        for k in after[2:4]:                          # the 3rd and 4th cycle after the ramp
            sel = (pt > strikes[k] + 0.05) & (pt < strikes[k] + 0.3)
            if not sel.any():
                continue
            rel = abs(np.median(est[sel]) - true_dur[k]) / true_dur[k]
            assert rel < 0.08, f"cycle after the ramp ending at {ramp_end} s: estimate off by {rel:.1%}"
            checked += 1
    assert checked >= 3
    # The change itself is real: durations differ by more than the tolerance between speeds.
    assert np.ptp(true_dur) > 0.15
