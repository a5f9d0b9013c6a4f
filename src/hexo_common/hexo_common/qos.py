"""The QoS profiles of the HEXO graph, named once, with their depths decided once.

Every node of the three packages takes its publishers' and subscriptions' QoS from here, so two
ends of a topic never disagree by accident (a reliable subscription to a best-effort publisher
receives nothing; a volatile late joiner misses a latched status).

| profile | reliability | durability | depth | for |
|---|---|---|---|---|
| SENSOR | best effort | volatile | 5 | sensor publishers (as `qos_profile_sensor_data`): a late sample is worth less than the next |
| sensor_stream(depth) | best effort | volatile | 500 | a consumer that needs EVERY sample of a cycle (phase detection, the adapter's cycle buffer) |
| RELIABLE | reliable | volatile | 10 | commands, references, weights, diagnostics |
| RELIABLE_DEEP | reliable | volatile | 50 | event streams a consumer must not lose in a burst (gait events) |
| STATUS | reliable | transient local | 1 | the latched state (`/hexo/status`): a late joiner gets the last one |
| STATUS_VIEW | reliable | transient local | 5 | a subscriber of a latched topic that keeps a few |
| HEARTBEAT | best effort | volatile | 1 | liveness (`/hexo/base_heartbeat`): only the newest counts |
| CLOCK | reliable | volatile | 10 | /clock from a simulator or the bag player |
| GROUND_TRUTH | reliable | volatile | 100 | the simulator's truth and true gait events (tests compare every one) |

Imports rclpy (the ROS-free modules of hexo_common do not import this one).
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

SENSOR_STREAM_DEPTH = 500


def _profile(depth: int, reliable: bool, latched: bool = False) -> QoSProfile:
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


SENSOR: QoSProfile = qos_profile_sensor_data
RELIABLE: QoSProfile = _profile(10, reliable=True)
RELIABLE_DEEP: QoSProfile = _profile(50, reliable=True)
STATUS: QoSProfile = _profile(1, reliable=True, latched=True)
STATUS_VIEW: QoSProfile = _profile(5, reliable=True, latched=True)
HEARTBEAT: QoSProfile = _profile(1, reliable=False)
CLOCK: QoSProfile = _profile(10, reliable=True)
GROUND_TRUTH: QoSProfile = _profile(100, reliable=True)


def sensor_stream(depth: int = SENSOR_STREAM_DEPTH) -> QoSProfile:
    """Best effort like SENSOR (so it matches the sensor publishers), with a deep queue: a consumer
    that needs EVERY sample of a cycle must not lose a burst while its callback is busy.
    `depth` >= 1 (messages); raises ValueError otherwise."""
    if isinstance(depth, bool) or not isinstance(depth, int) or depth < 1:
        raise ValueError(f"QoS depth must be an integer >= 1, got {depth!r}")
    return _profile(depth, reliable=False)


def best_effort(depth: int) -> QoSProfile:
    """Best effort, volatile, KEEP_LAST `depth` (>= 1): a viewer that keeps a few recent samples."""
    if isinstance(depth, bool) or not isinstance(depth, int) or depth < 1:
        raise ValueError(f"QoS depth must be an integer >= 1, got {depth!r}")
    return _profile(depth, reliable=False)
