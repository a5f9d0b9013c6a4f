"""hexo-learn: learning from bags reproduces ProMP.fit on the same cycles computed without bags."""
import csv

import numpy as np
import pytest

pytest.importorskip("hexo_msgs.msg", reason="hexo_msgs not built/sourced (make build + source tools/env.sh)")

from support.gait_data import gait_file  # noqa: E402
from support.walks import synthetic_walk  # noqa: E402
from hexo_common import topics  # noqa: E402
from hexo_motion.core import promp_io  # noqa: E402
from hexo_motion.core.cycles import phase_from_times, resample_cycle  # noqa: E402
from hexo_motion.core.cycle_segmentation import heel_strikes  # noqa: E402
from hexo_motion.core.gait_event_detection import detect_force_events  # noqa: E402
from hexo_motion.offline.shoe_model import shoe_forces  # noqa: E402
from hexo_motion.core.promp import ProMP  # noqa: E402
from hexo_motion.offline import importer  # noqa: E402
from hexo_motion.offline.cli import learn_main  # noqa: E402
from hexo_motion.offline.learn import learn_from_bags  # noqa: E402

E = 150
NAMES = importer.JOINT_NAMES


def _cycle(t, q, t0, t1):
    keep = (t >= t0) & (t < t1)
    return resample_cycle(q[keep], E, phase=phase_from_times(t[keep], t0, t1))


def _paired_demos(t, pos, strikes_l, strikes_r):
    """Independent pairing: left cycle k with the right cycle whose strike falls inside it."""
    demos = []
    for a, b in zip(strikes_l[:-1], strikes_l[1:]):
        inside = [k for k, s in enumerate(strikes_r[:-1]) if a <= s < b]
        if not inside:
            continue
        ra, rb = strikes_r[inside[0]], strikes_r[inside[0] + 1]
        demos.append(np.column_stack([_cycle(t, pos[:, :2], a, b), _cycle(t, pos[:, 2:], ra, rb)]))
    return demos


def test_learning_from_a_bag_equals_promp_fit_on_the_same_cycles(tmp_path):
    walk = synthetic_walk(strides=10, noise=0.005, seed=3)
    bag = importer.write_walk(walk, tmp_path / walk.name, __file__)
    model, report = learn_from_bags([bag])
    # (a) the core directly on the same force arrays: identical cycles, identical model
    forces = shoe_forces(walk.shoe_time_s, walk.stance, walk.body_mass_kg * importer.GRAVITY)
    hs = {leg: heel_strikes(detect_force_events(walk.shoe_time_s, forces[:, 2 * k], forces[:, 2 * k + 1], leg))
          for k, leg in enumerate(("left", "right"))}
    # the right foot is in stance at the first sample: a strike there (if any) opens no cycle
    hs["right"] = hs["right"][hs["right"] > walk.shoe_time_s[0]]
    demos = _paired_demos(walk.time_s, walk.positions, hs["left"], hs["right"])
    direct = ProMP.fit(demos, NAMES)
    assert report.demos.shape == (9, E, 4) and len(demos) == 9
    np.testing.assert_allclose(model.mean_w, direct.mean_w, atol=1e-12)
    np.testing.assert_allclose(model.cov_w, direct.cov_w, atol=1e-12)
    # (b) against the TRUE strike times (k * stride): the force detector reports the strike ~2.9 ms
    # late (5 % threshold on a 66 ms loading ramp), 0.27 % of the 1.1 s cycle; the knee curve's
    # slope is at most 0.55 * 2 pi + 0.1 * 4 pi = 4.7 rad per cycle, so the means may differ by
    # up to ~0.013 rad
    true_l = np.arange(10) * walk.stride_time_s
    truth_demos = _paired_demos(walk.time_s, walk.positions, true_l, true_l + 0.5 * walk.stride_time_s)
    assert len(truth_demos) == 9
    truth = ProMP.fit(truth_demos, NAMES)
    z = np.arange(E) / E
    assert np.max(np.abs(model.mean_trajectory(z) - truth.mean_trajectory(z))) < 0.015
    assert [j.cycles_used for j in report.joints] == [9] * 4
    assert all(j.fit_rmse < 0.01 for j in report.joints)       # 5 mrad noise + basis error


def test_cli_writes_model_and_plot(tmp_path, capsys):
    walk = synthetic_walk(strides=6)
    bag = importer.write_walk(walk, tmp_path / walk.name, __file__)
    out, fig = tmp_path / "m.json", tmp_path / "m.png"
    assert learn_main([str(bag), "-o", str(out), "--plot", str(fig)]) == 0
    model = promp_io.load(out)
    assert model.joint_names == NAMES and model.num_demos == 5
    assert fig.stat().st_size > 10_000
    assert "left_knee" in capsys.readouterr().out
    assert "dmp_baseline" in model.metadata


@pytest.mark.realdata
def test_nonan_subject_bag_fit_matches_the_labelled_cycles(tmp_path):
    src = gait_file("nonan_gaitprint_timeseries.csv")
    subject = "gaitprint_healthy_young"
    (bag,) = importer.import_files([src], tmp_path, subjects=[subject])
    model, report = learn_from_bags([bag])
    with open(src, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["subject"] == subject]
    side = {s: [r for r in rows if r["side"] == s] for s in "LR"}
    t = np.array([float(r["time_s"]) for r in side["L"]])
    pos = np.column_stack([[float(r[c]) for r in side[s]] for s in "LR" for c in ("hip_flexion_rad", "knee_flexion_rad")])
    hs = {s: t[[r["heel_strike"] == "1" for r in side[s]]] for s in "LR"}
    demos = _paired_demos(t, pos, hs["L"], hs["R"])
    labelled = ProMP.fit(demos, NAMES)
    # same cycles (the force path finds every labelled strike, nothing else) ...
    assert report.demos.shape[0] == len(demos)
    # ... and the same mean up to the detection delay: the force strike is ~2.7 ms after the label
    # (5 % threshold on the 60 ms loading ramp); knee swing velocity peaks at ~8 rad/s in these
    # walks, so pointwise differences up to ~0.022 rad are expected, ~0.008 rad RMS
    z = np.arange(E) / E
    diff = model.mean_trajectory(z) - labelled.mean_trajectory(z)
    assert np.max(np.abs(diff)) < 0.03
    assert np.sqrt(np.mean(diff ** 2)) < 0.012      # ~ delay x RMS joint velocity (~3 rad/s)


def test_recorded_gait_events_are_the_fallback_without_shoe_forces(tmp_path):
    """A bag with joint states and /hexo/gait_events only (e.g. recorded from the live graph)."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from hexo_motion.bag import Rosbag2McapWriter
    from hexo_msgs.msg import GaitEvent

    walk = synthetic_walk(strides=6)
    T = walk.stride_time_s
    strikes = sorted([(k * T, "left") for k in range(6)] + [((k + 0.5) * T, "right") for k in range(6)])
    with Rosbag2McapWriter(tmp_path / "rec", fsync=False) as bag:
        bag.add_topic(topics.JOINT_STATES, "sensor_msgs/msg/JointState")
        bag.add_topic(topics.GAIT_EVENTS, "hexo_msgs/msg/GaitEvent")
        ev = iter(strikes)
        nxt = next(ev)
        for t, q in zip(walk.time_s, walk.positions):
            ns = int(round(t * 1e9))
            while nxt is not None and nxt[0] <= t:
                m = GaitEvent()
                m.leg, m.type, m.accepted, m.cycle_valid, m.source = nxt[1], GaitEvent.HEEL_STRIKE, True, True, "force"
                ens = int(round(nxt[0] * 1e9))
                m.event_time.sec, m.event_time.nanosec = ens // 10**9, ens % 10**9
                bag.write(topics.GAIT_EVENTS, serialize_message(m), ns)
                nxt = next(ev, None)
            js = JointState(name=list(NAMES), position=[float(x) for x in q])
            js.header.stamp.sec, js.header.stamp.nanosec = ns // 10**9, ns % 10**9
            bag.write(topics.JOINT_STATES, serialize_message(js), ns)
    model, report = learn_from_bags([tmp_path / "rec"])
    assert report.event_sources == {"recorded": 1}
    true_l = np.arange(6) * T
    truth = ProMP.fit(_paired_demos(walk.time_s, walk.positions, true_l, true_l + 0.5 * T), NAMES)
    assert report.demos.shape[0] == 5
    # right strikes fall exactly on sample instants; after rounding to ns a sample may switch
    # cycles, which moves the resampled cycle by ~1e-5 rad
    np.testing.assert_allclose(model.mean_w, truth.mean_w, atol=1e-4)
