"""Import -> play -> record: the bag_player and recorder processes carry a walk bag over DDS
without losing, reordering or altering a message, and keep its timing.

The walk: the first 12 s of one real NONAN subject as the importer converts it (joint states,
shoe forces, two foot IMUs, 200 Hz each: 9 600 messages), played at rate 2 (6 s wall, 1 600
messages/s); without the real data a synthetic walk is imported instead, so the round trip is
always exercised. Why not the whole 50 s walk at rate 5: those topics are best-effort (sensor
QoS, as recorded), and at 4 000 messages/s on the shared 2-core machine at load ~7 the recorder
lost a burst of ~18 consecutive messages per topic once (measured); losing samples under
overload is what best-effort means, not a defect of the player or recorder.

What "preserves every timestamp" means once the player re-times a bag to the wall clock:

* the header stamps inside the messages are identical (every field of every message is compared
  after deserialization, and the CDR bytes too);
* the log times are the recorder's receive times: their spacing equals the original spacing
  divided by the rate, up to the scheduling lateness of the two processes. Measured on the shared
  2-core machine: median |deviation| 0.1 ms wall, max 9-14 ms at load ~4, and with the full
  walk at rate 5 at load ~3 median 1.4 ms, max 184 ms (a busy moment makes the player late; it
  catches up instead of drifting, because each message is due at start + (log_time - first) /
  rate). The bounds: median 10 ms, max 1 s wall (5 x the worst seen; a player that drifted or
  ignored the rate would be off by seconds), and no message more than 10 ms early (the player
  never publishes before a message's due time);
* /clock was published, and carries the bag time: monotonic, inside the bag's time range, and at
  each recorded /clock message equal to the bag time the wall clock says it should be (same
  lateness bound).

The absolute speed is not asserted beyond those bounds (no timing assertions in tests)."""
from __future__ import annotations

import dataclasses
import os
import random
import time

import numpy as np
import pytest

pytest.importorskip("hexo_msgs.msg", reason="hexo_msgs not built/sourced (make build + source tools/env.sh)")

from support.gait_data import GAIT_DATA  # noqa: E402
from support.walks import synthetic_walk  # noqa: E402
from hexo_common import topics  # noqa: E402
from hexo_motion.bag import BagReader  # noqa: E402
from hexo_motion.demo.processes import NodeProcess, ros_env  # noqa: E402
from hexo_motion.offline import importer  # noqa: E402

pytestmark = pytest.mark.ros

RATE = 2.0
WALK_SECONDS = 12.0
MEDIAN_LATENESS = 0.010     # s wall
MAX_LATENESS = 1.0          # s wall
EARLY = 0.010               # s wall


def _first_seconds(walk, seconds):
    """The walk cut to its first ``seconds`` (the importer's own Walk, then written by it)."""
    keep = walk.time_s < seconds
    imu = {leg: importer.FootImu(f.time_s[f.time_s < seconds], f.gyr[f.time_s < seconds],
                                 None if f.acc is None else f.acc[f.time_s < seconds],
                                 None if f.orientation is None else f.orientation[f.time_s < seconds])
           for leg, f in walk.foot_imu.items()}
    stance = {leg: iv[iv[:, 0] < seconds] for leg, iv in walk.stance.items()}
    return dataclasses.replace(walk, time_s=walk.time_s[keep], positions=walk.positions[keep], stance=stance,
                               shoe_time_s=walk.shoe_time_s[walk.shoe_time_s < seconds], foot_imu=imu)


def _walk_bag(root):
    """The first WALK_SECONDS of the NONAN middle-aged subject's walk as imported (joint states,
    shoe forces, both foot IMUs at 200 Hz), or a synthetic walk when the real data is absent."""
    src = GAIT_DATA / "nonan_gaitprint_timeseries.csv"
    if src.is_file():
        (walk,) = importer.walks_from_file(src, subjects=["gaitprint_healthy_middle"])
        walk = _first_seconds(walk, WALK_SECONDS)
    else:
        walk = synthetic_walk(strides=int(WALK_SECONDS / 1.1))
    return importer.write_walk(walk, root / walk.name, src if src.is_file() else __file__)


def _by_topic(bag):
    out = {}
    for m, msg in BagReader(bag).typed_messages():
        out.setdefault(m.topic, []).append((m, msg))
    return out


def _ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


@pytest.fixture(scope="module")
def round_trip(tmp_path_factory):
    root = tmp_path_factory.mktemp("replay_roundtrip")
    bag = _walk_bag(root / "imported")
    topics = sorted(BagReader(bag).topics())
    env = ros_env(domain_id=random.Random(os.getpid() * 13).randrange(120, 230))
    recorded = root / "recorded"
    recorder = NodeProcess.node("hexo_motion", "recorder", root, env,
                                args=["-o", str(recorded), "--topics", *topics, "/clock"])
    try:
        time.sleep(1.0)
        player = NodeProcess.node("hexo_motion", "bag_player", root, env,
                                  args=[str(bag), "--rate", str(RATE), "--wait-for-subscribers", "15"])
        code = player.wait(120)
        player.stop()
        time.sleep(0.5)                       # let the recorder take the last samples
    finally:
        rec_code = recorder.stop()
    assert code == 0, player.log_tail()
    assert rec_code == 0, recorder.log_tail()
    return {"original": _by_topic(bag), "recorded": _by_topic(recorded), "topics": topics,
            "player_log": player.log_tail(), "recorder_log": recorder.log_tail()}


def test_every_message_arrives_unchanged_in_order(round_trip):
    orig, rec = round_trip["original"], round_trip["recorded"]
    assert set(round_trip["topics"]) >= {topics.JOINT_STATES, topics.SHOE_FORCES}
    for topic in round_trip["topics"]:
        a, b = orig[topic], rec.get(topic, [])
        assert len(b) == len(a), f"{topic}: recorded {len(b)} of {len(a)}\n{round_trip['recorder_log']}"
        assert a[0][0].type_name == b[0][0].type_name
        for k, ((ma, xa), (mb, xb)) in enumerate(zip(a, b)):
            assert xb == xa, f"{topic} message {k} differs after the round trip"
            assert mb.data == ma.data, f"{topic} message {k}: CDR bytes differ"
            assert _ns(xb.header.stamp) == _ns(xa.header.stamp) == ma.log_time
    # the shoe-force messages carry two more stamps (one per foot)
    for (_, xa), (_, xb) in zip(orig[topics.SHOE_FORCES], rec[topics.SHOE_FORCES]):
        assert _ns(xb.left_stamp) == _ns(xa.left_stamp) and _ns(xb.right_stamp) == _ns(xa.right_stamp)


def _lateness(round_trip):
    """Per data message: recorded wall offset - original offset / RATE (s), median-aligned; and
    the map bag time -> expected wall time (o0, r0, median) it was aligned with."""
    orig, rec = round_trip["original"], round_trip["recorded"]
    o = np.array([m.log_time for t in round_trip["topics"] for m, _ in orig[t]], dtype=np.int64)
    r = np.array([m.log_time for t in round_trip["topics"] for m, _ in rec[t]], dtype=np.int64)
    o0, r0 = int(o.min()), int(r[np.argmin(o)])
    dev = (r - r0) / 1e9 - (o - o0) / 1e9 / RATE
    median = float(np.median(dev))
    return dev - median, (o0, r0, median)


def test_log_time_spacing_is_the_original_divided_by_the_rate(round_trip):
    dev, _ = _lateness(round_trip)
    summary = f"lateness s wall: median |.| {np.median(np.abs(dev)):.4f}, min {dev.min():.4f}, max {dev.max():.4f}"
    print(summary)
    assert np.median(np.abs(dev)) <= MEDIAN_LATENESS, summary
    assert dev.max() <= MAX_LATENESS, summary
    assert dev.min() >= -EARLY, summary
    # within each topic the order of log times is the original order (no reordering in transit)
    for t in round_trip["topics"]:
        times = [m.log_time for m, _ in round_trip["recorded"][t]]
        assert times == sorted(times)


def test_clock_was_published_with_the_bag_time(round_trip):
    clock = round_trip["recorded"].get("/clock", [])
    assert len(clock) >= 10, round_trip["player_log"]
    values = np.array([_ns(c.clock) for _, c in clock], dtype=np.int64)
    wall = np.array([m.log_time for m, _ in clock], dtype=np.int64)
    orig_times = [m.log_time for t in round_trip["topics"] for m, _ in round_trip["original"][t]]
    assert np.all(np.diff(values) >= 0), "/clock went backwards"
    assert min(orig_times) <= values.min() and values.max() <= max(orig_times)
    # The bag time a /clock message carries = the bag time its receipt time maps to with the
    # data messages' alignment (wall = r0 + median + (bag - o0) / RATE), within the lateness bounds.
    _, (o0, r0, median) = _lateness(round_trip)
    error = (values - o0) / 1e9 / RATE - ((wall - r0) / 1e9 - median)           # s wall
    summary = f"/clock - expected (s wall): median {np.median(error):.4f}, max |.| {np.abs(error).max():.4f}"
    print(summary)
    assert abs(np.median(error)) <= MEDIAN_LATENESS, summary
    assert np.abs(error).max() <= MAX_LATENESS, summary
