"""Seconds -> (sec, nanosec) carries at the second boundary (the bug it replaces: 1.9999999999 s
became sec=1, nanosec=0)."""
import math

import pytest
from hypothesis import given, strategies as st

from hexo_common.timeconv import seconds_to_sec_nanosec, sec_nanosec_to_seconds


@pytest.mark.parametrize("t, expected", [
    (1.9999999999, (2, 0)),            # rounds up across the boundary: carried, not wrapped
    (1.9999999994, (1, 999_999_999)),
    (0.0, (0, 0)),
    (1.5, (1, 500_000_000)),
    (-0.25, (-1, 750_000_000)),        # ROS time of a negative duration: sec floor, nanosec >= 0
    (1_700_000_000.123456789, (1_700_000_000, 123_456_768)),   # float64 resolution at epoch scale
])
def test_boundaries(t, expected):
    assert seconds_to_sec_nanosec(t) == expected


@given(st.floats(-1e6, 1e10))
def test_nanosecond_in_range_and_round_trip(t):
    sec, ns = seconds_to_sec_nanosec(t)
    assert 0 <= ns < 1_000_000_000
    assert abs(sec_nanosec_to_seconds(sec, ns) - t) <= 1e-9 + abs(t) * 1e-15


def test_non_finite_refused():
    with pytest.raises(ValueError, match="finite"):
        seconds_to_sec_nanosec(math.inf)
