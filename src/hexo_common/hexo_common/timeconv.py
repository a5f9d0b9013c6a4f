"""Seconds <-> ROS time (builtin_interfaces/Time) without the one-second trap.

`int(t)` and `round((t - int(t)) * 1e9)` separately turn 1.9999999999 s into sec=1, nanosec=0 (the
rounded nanoseconds reach 1e9 and are wrapped away): a stamp one second in the past. Rounding the
whole time to integer nanoseconds first and then splitting carries correctly.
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
    return sec + nanosec * 1e-9
