"""QoS profiles in rosbag2's ``offered_qos_profiles`` form, and the choices rosbag2 makes with them.

The text is what ``rosbag2_storage::serialize_rclcpp_qos_vector`` writes (metadata version 9,
Jazzy): a yaml-cpp sequence of maps with the policy names as rmw strings (``keep_last``,
``reliable``, ``volatile``, ``automatic``...) and durations as ``{sec, nsec}``. Older bags
(version <= 8) carry the policies as integers; :func:`parse_offered_qos` reads both, and maps the
Foxy-era "infinite" durations to ``RMW_DURATION_INFINITE`` like rosbag2 does.

Pure Python: the rclpy conversions import rclpy lazily so the recorder-free tools need no ROS.
"""
from __future__ import annotations

from . import yaml_cpp

#: RMW_DURATION_INFINITE in Jazzy's rmw ({INT64_MAX, 999999999}).
INFINITE = (9223372036854775807, 999999999)
_FOXY_INFINITES = {(9223372036, 854775807), (0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF)}
_INT64_MAX = 9223372036854775807

# rmw enum values (rmw/types.h) for metadata version <= 8 bags.
_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown", 4: "best_available"}
_DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown", 4: "best_available"}
_LIVELINESS = {0: "system_default", 1: "automatic", 2: "manual_by_node", 3: "manual_by_topic",
               4: "unknown", 5: "best_available"}

_KEYS = ("history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
         "liveliness_lease_duration", "avoid_ros_namespace_conventions")


def qos_dict(history="keep_last", depth=10, reliability="reliable", durability="volatile",
             deadline=INFINITE, lifespan=INFINITE, liveliness="automatic",
             liveliness_lease_duration=INFINITE, avoid_ros_namespace_conventions=False) -> dict:
    """One profile as rosbag2 stores it (defaults: what a default rclpy publisher offers)."""
    return {
        "history": history, "depth": int(depth), "reliability": reliability,
        "durability": durability,
        "deadline": {"sec": int(deadline[0]), "nsec": int(deadline[1])},
        "lifespan": {"sec": int(lifespan[0]), "nsec": int(lifespan[1])},
        "liveliness": liveliness,
        "liveliness_lease_duration": {"sec": int(liveliness_lease_duration[0]),
                                      "nsec": int(liveliness_lease_duration[1])},
        "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions),
    }


def serialize_offered_qos(profiles) -> str:
    """The channel-metadata text for a list of profile dicts (``[]`` when empty, like rosbag2)."""
    return yaml_cpp.dump([{k: p[k] for k in _KEYS} for p in profiles])


def _policy(value, table: dict) -> str:
    if isinstance(value, int) and not isinstance(value, bool):
        return table.get(value, "unknown")
    return str(value).lower()


def _duration(node) -> tuple[int, int]:
    sec, nsec = int(node["sec"]), int(node["nsec"])
    return INFINITE if (sec, nsec) in _FOXY_INFINITES else (sec, nsec)


def parse_offered_qos(text) -> list[dict]:
    """Profile dicts from ``offered_qos_profiles`` text (v8 or v9) or an already-parsed list."""
    import yaml

    if text is None or text == "":
        return []
    items = yaml.safe_load(text) if isinstance(text, str) else text
    if not items:
        return []
    if not isinstance(items, list):
        raise ValueError(f"offered_qos_profiles is not a YAML sequence: {text!r}")
    out = []
    for item in items:
        out.append(qos_dict(
            history=_policy(item.get("history", "unknown"), _HISTORY),
            depth=item.get("depth", 0),
            reliability=_policy(item.get("reliability", "unknown"), _RELIABILITY),
            durability=_policy(item.get("durability", "unknown"), _DURABILITY),
            deadline=_duration(item.get("deadline", {"sec": 0, "nsec": 0})),
            lifespan=_duration(item.get("lifespan", {"sec": 0, "nsec": 0})),
            liveliness=_policy(item.get("liveliness", "unknown"), _LIVELINESS),
            liveliness_lease_duration=_duration(item.get("liveliness_lease_duration", {"sec": 0, "nsec": 0})),
            avoid_ros_namespace_conventions=item.get("avoid_ros_namespace_conventions", False),
        ))
    return out


# ---------------------------------------------------------------------------------------------
# rclpy conversions (lazy imports)

def _rclpy_duration_to_pair(duration) -> tuple[int, int]:
    ns = int(duration.nanoseconds)
    if ns >= _INT64_MAX:
        return INFINITE
    return ns // 1_000_000_000, ns % 1_000_000_000


def dict_from_rclpy(profile) -> dict:
    """A profile dict from an rclpy ``QoSProfile`` (e.g. ``TopicEndpointInfo.qos_profile``)."""
    return qos_dict(
        history=profile.history.name.lower(), depth=profile.depth,
        reliability=profile.reliability.name.lower(), durability=profile.durability.name.lower(),
        deadline=_rclpy_duration_to_pair(profile.deadline),
        lifespan=_rclpy_duration_to_pair(profile.lifespan),
        liveliness=profile.liveliness.name.lower(),
        liveliness_lease_duration=_rclpy_duration_to_pair(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions,
    )


def subscription_qos_for_offers(offers: list[dict], depth: int = 1000):
    """The request rosbag2's ``adapt_request_to_offers`` makes, with a deeper queue.

    Reliable only if every publisher offers reliable; transient_local only if all do (so latched
    messages are received); otherwise best_effort / volatile, which matches every publisher.
    The history depth is ours: rosbag2 asks for 10, which a Python recorder cannot keep up with
    at 500 Hz bursts; a deep keep_last queue lets DDS buffer while the writer thread compresses.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = bool(offers) and all(o["reliability"] == "reliable" for o in offers)
    latched = bool(offers) and all(o["durability"] == "transient_local" for o in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _effectively_same(a: dict, b: dict) -> bool:
    return all(a[k] == b[k] for k in ("reliability", "durability", "deadline", "liveliness",
                                       "liveliness_lease_duration"))


def publisher_qos_for_recorded(offers: list[dict], depth: int = 10):
    """What the player offers, like rosbag2's ``adapt_offer_to_recorded_offers``.

    All recorded publishers effectively equal -> their reliability/durability (and finite
    deadline/lifespan/liveliness lease) with a keep_last history; mixed or missing -> the rclpy
    default publisher profile (reliable, volatile), which any default subscriber accepts.
    """
    from rclpy.duration import Duration
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                           ReliabilityPolicy)

    profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth)
    if not offers or not all(_effectively_same(offers[0], o) for o in offers[1:]):
        return profile
    ref = offers[0]
    if ref["reliability"] in ("reliable", "best_effort"):
        profile.reliability = ReliabilityPolicy[ref["reliability"].upper()]
    if ref["durability"] in ("volatile", "transient_local"):
        profile.durability = DurabilityPolicy[ref["durability"].upper()]
    if ref["history"] == "keep_last":
        profile.depth = max(depth, int(ref["depth"]))

    def finite(node):
        pair = (node["sec"], node["nsec"])
        return pair not in (INFINITE, (0, 0)) and pair[0] < 2**31

    if finite(ref["deadline"]):
        profile.deadline = Duration(seconds=ref["deadline"]["sec"], nanoseconds=ref["deadline"]["nsec"])
    if finite(ref["lifespan"]):
        profile.lifespan = Duration(seconds=ref["lifespan"]["sec"], nanoseconds=ref["lifespan"]["nsec"])
    if ref["liveliness"] in ("automatic", "manual_by_topic"):
        profile.liveliness = LivelinessPolicy[ref["liveliness"].upper()]
        lease = ref["liveliness_lease_duration"]
        if finite(lease):
            profile.liveliness_lease_duration = Duration(seconds=lease["sec"], nanoseconds=lease["nsec"])
    return profile
