"""The live graph, closed loop: simulated wearer -> CAN -> bridge -> gait phase -> ProMP generator
-> reference -> CAN -> simulated exoskeleton, with the PI^BB adapter updating at each heel strike.

Every node is a real process over DDS (shared memory only). One walk of a subject unlike the
training wearers serves several checks: adaptation halves the error, the adapter resumes after
being killed, and adversarial weights never push a reference past the configured limits."""
from __future__ import annotations

import json
import time

import numpy as np
import pytest

from hexo_motion.core.tracking_metrics import per_cycle_rmse

from .conftest import Listener, sim_host, start

pytestmark = pytest.mark.ros

LIMITS = {"limits.position_min": [-0.3, 0.0, -0.3, 0.0], "limits.position_max": [0.7, 1.3, 0.7, 1.3],
          "limits.velocity_max": [5.0, 9.0, 5.0, 9.0]}


def _t(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


@pytest.fixture(scope="module")
def closed_loop(domain_env, training_model, tmp_path_factory):
    from hexo_msgs.msg import AdaptationReport, GaitEvent, JointReference, ProMPWeights
    from sensor_msgs.msg import JointState

    logs = tmp_path_factory.mktemp("closed_loop_logs")
    state = logs / "adapter_state.json"
    listener = Listener(domain_env, {"/hexo/reference": (JointReference, True), "/hexo/joint_states": (JointState, False),
                                     "/hexo/gait_events": (GaitEvent, True), "/hexo/adaptation": (AdaptationReport, True),
                                     "/hexo/promp_weights": (ProMPWeights, True)})
    adapter_params = {"model_file": str(training_model), "state_file": str(state), "seed": 3}
    procs = [start(domain_env, logs, "hexo_motion", "gait_phase"),
             start(domain_env, logs, "hexo_motion", "promp_generator", {"model_file": str(training_model), **LIMITS}),
             start(domain_env, logs, "hexo_motion", "pibb_adapter", adapter_params)]
    result = {"logs": logs, "state": state}
    try:
        time.sleep(3.0)
        sim = sim_host(domain_env, logs, "new_short_light", seconds=32.0, seed=5, channel="hexo_closed_loop")
        procs.append(sim)
        t0 = time.monotonic()
        # Kill the adapter mid-walk (SIGKILL: no chance to save anything at exit) and restart it,
        # after the adaptation phase that the first test measures (a process start on 2 cores
        # briefly starves the others, which is not what that test is about).
        while time.monotonic() - t0 < 30.0:         # 15 s of walking at half speed
            time.sleep(0.1)
        reports_before_kill = list(listener.get("/hexo/adaptation"))
        refs_so_far = listener.get("/hexo/reference")
        result["kill_sim"] = _t(refs_so_far[-1][1].header.stamp) if refs_so_far else 0.0
        procs[2].proc.kill()
        procs[2].stop()
        persisted = json.loads(state.read_text())
        result["persisted_updates"] = persisted["legs"]["left"]["updates"]
        result["reports_before_kill"] = reports_before_kill
        procs[2] = start(domain_env, logs, "hexo_motion", "pibb_adapter", adapter_params)
        # Adversarial weights at the end of the walk: the references must still respect the limits.
        while time.monotonic() - t0 < 48.0:         # 24 s of walking
            time.sleep(0.1)
        result["adversarial_from"] = time.monotonic()
        refs_so_far = listener.get("/hexo/reference")
        result["adversarial_from_sim"] = _t(refs_so_far[-1][1].header.stamp) if refs_so_far else 0.0
        pub = listener.publisher(ProMPWeights, "/hexo/promp_weights")
        rng = np.random.default_rng(0)
        n = 10
        while sim.alive() and time.monotonic() - t0 < 80.0:
            for leg in ("left", "right"):
                msg = ProMPWeights(leg=leg, joint_names=[f"{leg}_hip", f"{leg}_knee"], num_basis=n,
                                   mean=rng.normal(0.0, 3.0, 2 * n).tolist(), version=10_000)
                pub.publish(msg)
            time.sleep(0.3)
        sim.wait(60)
        time.sleep(0.5)
        result.update({k: listener.get(k) for k in listener.data})
        result["adapter_log"] = procs[2].log_tail(40)
    finally:
        for p in reversed(procs):
            p.stop()
        listener.close()
    return result


def _per_cycle(result, until):
    refs = [(m.header.stamp, m) for _, m in result["/hexo/reference"] if _t(m.header.stamp) < until]
    js = [m for _, m in result["/hexo/joint_states"] if _t(m.header.stamp) < until]
    strikes = [_t(m.event_time) for _, m in result["/hexo/gait_events"]
               if m.leg == "left" and m.type == m.HEEL_STRIKE and m.accepted and _t(m.event_time) < until]
    ref_t = np.array([_t(s) for s, _ in refs])
    ref_q = np.array([m.position[:2] for _, m in refs])
    js_t = np.array([_t(m.header.stamp) for m in js])
    js_q = np.array([[m.position[list(m.name).index(j)] for j in ("left_hip", "left_knee")] for m in js])
    strikes = np.array([s for s in strikes if s >= ref_t[0]])
    return per_cycle_rmse(ref_t, ref_q, js_t, js_q, strikes)


def test_adaptation_halves_the_error_within_five_cycles_and_stays_there(closed_loop):
    reports = [m for _, m in closed_loop["/hexo/adaptation"] if m.leg == "left"]
    assert len(reports) >= 8, closed_loop["adapter_log"]
    # Cycle 1 is walked before any reference exists: its R is the offline model's error on it (the
    # adapter's first report). Later cycles: the reference actually sent vs the encoder.
    first = reports[0].total_cost_before
    r = _per_cycle(closed_loop, until=closed_loop["kill_sim"])
    live = np.sqrt(np.nanmean(r ** 2, axis=1))
    live = live[~np.isnan(live)]
    total = np.concatenate([[first], live])
    assert total.size >= 8
    assert total[5] <= 0.5 * total[0], f"per-cycle R {np.round(total, 3)}"
    assert np.all(total[5:] <= 0.5 * total[0]), f"per-cycle R {np.round(total, 3)}"
    # The adapter's own view agrees: the weights in use predict every later cycle far better.
    before_kill = [m for _, m in closed_loop["reports_before_kill"] if m.leg == "left"]
    later = [m.total_cost_before for m in before_kill[5:]]
    assert later and max(later) <= 0.5 * first, f"adapter R_before {np.round([m.total_cost_before for m in reports], 3)}"


def test_killed_adapter_resumes_from_its_persisted_state(closed_loop):
    before = [m for _, m in closed_loop["reports_before_kill"] if m.leg == "left"]
    after = [m for _, m in closed_loop["/hexo/adaptation"] if m.leg == "left"][len(before):]
    assert before and after, closed_loop["adapter_log"]
    # Every update was persisted before the kill, and the restarted adapter continues counting.
    assert closed_loop["persisted_updates"] == before[-1].update_index
    assert after[0].update_index == before[-1].update_index + 1
    assert "resumed from" in (closed_loop["logs"] / "pibb_adapter.log").read_text()


def test_references_never_exceed_the_limits_even_under_adversarial_weights(closed_loop):
    refs = [m for _, m in closed_loop["/hexo/reference"]]
    assert len(refs) > 2000
    pos = np.array([m.position for m in refs])
    vel = np.array([m.velocity for m in refs])
    lo, hi = np.array(LIMITS["limits.position_min"]), np.array(LIMITS["limits.position_max"])
    assert np.all(pos >= lo - 1e-12) and np.all(pos <= hi + 1e-12)
    assert np.all(np.abs(vel) <= np.array(LIMITS["limits.velocity_max"]) + 1e-12)
    late = [m for t, m in closed_loop["/hexo/reference"] if t > closed_loop["adversarial_from"] + 2.0]
    assert any(m.status == m.LIMITED for m in late), "adversarial weights never reached the limits"
