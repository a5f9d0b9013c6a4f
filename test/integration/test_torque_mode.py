"""The black-box cost mode live: pibb_adapter with cost_mode interaction_torque in the closed loop.

The demo's StageRunner (recorder, gait phase, generator, adapter, simulator + bridge, operator) on a
short walk: one perturbed rollout executed per cycle, scored by the torque the simulated drives
report, a mean update every 4 cycles (per-basis credit, the default)."""
from __future__ import annotations

import json
import time

import numpy as np
import pytest

pytestmark = pytest.mark.ros

UPDATE_EVERY = 4


def test_torque_mode_executes_one_rollout_per_cycle_and_updates(domain_env, training_model, tmp_path):
    from hexo_motion.bag.reader import BagReader
    from hexo_motion.demo.processes import NodeProcess
    from hexo_motion.demo.run import StageRunner, analyse_torque

    walk = StageRunner(tmp_path, domain_env, "virtual", 0.5)
    bag = walk.run("torque", "new_short_light", 20.0, 21, model=training_model,
                   adapter_params={"cost_mode": "interaction_torque", "torque.update_every": UPDATE_EVERY})
    reader = BagReader(bag)
    reports, weights = {"left": [], "right": []}, {"left": [], "right": []}
    for m in reader.messages(["/hexo/adaptation", "/hexo/promp_weights"]):
        msg = reader.deserialize(m)
        (reports if m.topic == "/hexo/adaptation" else weights)[msg.leg].append(msg)
    # the log of the process that hosts the adapter (alone, or composed: "a+b+pibb_adapter.log")
    log = next((tmp_path / "logs" / "torque").glob("*pibb_adapter*.log")).read_text()
    for leg in ("left", "right"):
        r = reports[leg]
        assert len(r) >= 2 * UPDATE_EVERY, f"{leg}: {len(r)} reports\n{log[-2000:]}"
        assert all(x.num_rollouts == 1 for x in r)                      # one walked rollout per cycle
        assert r[-1].update_index == len(r) // UPDATE_EVERY            # a mean update every 4 cycles
        # Every report comes with new weights to execute, each a different perturbation.
        executed = np.array([w.mean for w in weights[leg]])
        assert len(executed) == len(r)
        assert np.all(np.linalg.norm(np.diff(executed, axis=0), axis=1) > 0)
    # The drives were live: the rollouts were felt as interaction torque, cycle after cycle.
    # A stage that safe-stopped has no torque result, and says so (in ASSIST the tracking-error
    # interlock is live: one busy moment of the shared 2-core machine, a reference late for 0.2 s
    # while the wearer walks on, can trip it; measured once in a clean-clone CI run). The walk is
    # then not under control and no torque is claimed from it; what the adapter did is still checked.
    t = analyse_torque(bag)
    if "refused" in t:
        assert t["refused"].startswith("this stage safe-stopped") and t["control"]["safe_stops"] >= 1, t["refused"]
        print(f"torque stage not scored: {t['refused']}")
    else:
        torque = np.asarray(t["per_cycle_torque"])
        assert np.mean(np.nanmax(torque, axis=1) > 0.5) >= 0.5, np.round(torque, 2)

    # The black-box state was persisted after every cycle; a restarted adapter continues from it.
    state_file = tmp_path / "state" / "torque.json"
    saved = json.loads(state_file.read_text())["torque"]
    assert {leg: saved[leg]["updates"] for leg in ("left", "right")} == \
        {leg: reports[leg][-1].update_index for leg in ("left", "right")}
    again = NodeProcess.node("hexo_motion", "pibb_adapter", tmp_path / "logs" / "resume", domain_env, params={
        "model_file": str(training_model), "state_file": str(state_file), "cost_mode": "interaction_torque"})
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and "resumed from" not in again.log_path.read_text():
            time.sleep(0.2)
        text = again.log_path.read_text()
    finally:
        again.stop()
    counts = ", ".join(f"{leg} {saved[leg]['updates']} updates" for leg in ("left", "right"))
    assert f"resumed from {state_file}: {counts}" in text, text
