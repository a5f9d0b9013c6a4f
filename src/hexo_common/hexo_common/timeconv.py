"""Seconds <-> ROS time (builtin_interfaces/Time) without the one-second trap: the one place.

`int(t)` and `round((t - int(t)) * 1e9)` separately turn 1.9999999999 s into sec=1, nanosec=0 (the
rounded nanoseconds reach 1e9 and are wrapped away): a stamp one second in the past. Rounding the
whole time to integer nanoseconds first and then splitting carries correctly.

`to_sec`/`to_stamp` are the message helpers every node uses; this module imports no ROS package
at import time (`to_stamp` imports builtin_interfaces when called), so ROS-free code may use the
plain (sec, nanosec) functions.
"""
from __future__ import annotations

import math

NS_PER_S = 1_000_000_000


def seconds_to_sec_nanosec(t: float) -> tuple[int, int]:
    """(sec, nanosec) with 0 <= nanosec < 1e9 for `t` seconds (rounded to the nearest ns).
    Raises ValueError for a non-finite `t`."""
    if not math.isfinite(t):
        raise ValueError(f"time must be finite, got {t}")
    return divmod(int(round(t * NS_PER_S)), NS_PER_S)


def sec_nanosec_to_seconds(sec: int, nanosec: int) -> float:
    """Seconds (float) of a (sec, nanosec) pair."""
    return sec + nanosec * 1e-9


def to_sec(stamp) -> float:
    """Seconds of a builtin_interfaces/Time (or anything with `sec` and `nanosec`, e.g. a Duration)."""
    return stamp.sec + stamp.nanosec * 1e-9


def to_stamp(seconds: float):
    """builtin_interfaces/Time of `seconds`, rounded to the nearest ns and carried at the second
    boundary (1.9999999999 s -> sec=2, nanosec=0). Raises ValueError for a non-finite time."""
    from builtin_interfaces.msg import Time

    sec, nanosec = seconds_to_sec_nanosec(seconds)
    return Time(sec=sec, nanosec=nanosec)


def ns_to_stamp(ns: int):
    """builtin_interfaces/Time of an integer nanosecond time (exact; negative times floor the
    seconds, nanosec stays in [0, 1e9))."""
    from builtin_interfaces.msg import Time

    sec, nanosec = divmod(int(ns), NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)
