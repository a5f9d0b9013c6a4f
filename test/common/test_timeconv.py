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


# ---- the message helpers (builtin_interfaces/Time): the same carry, in the one place every node uses
def test_to_stamp_carries_at_the_second_boundary():
    pytest.importorskip("builtin_interfaces")
    from hexo_common.timeconv import ns_to_stamp, to_sec, to_stamp

    stamp = to_stamp(1.9999999999)
    assert (stamp.sec, stamp.nanosec) == (2, 0)
    stamp = to_stamp(1.9999999994)
    assert (stamp.sec, stamp.nanosec) == (1, 999_999_999)
    assert to_sec(to_stamp(1.5)) == 1.5
    neg = to_stamp(-0.25)
    assert (neg.sec, neg.nanosec) == (-1, 750_000_000) and to_sec(neg) == -0.25
    exact = ns_to_stamp(1_999_999_999)
    assert (exact.sec, exact.nanosec) == (1, 999_999_999)
    with pytest.raises(ValueError, match="finite"):
        to_stamp(math.nan)


@given(st.floats(0, 1e10))
def test_msg_round_trip(t):
    pytest.importorskip("builtin_interfaces")
    from hexo_common.timeconv import to_sec, to_stamp

    stamp = to_stamp(t)
    assert 0 <= stamp.nanosec < 1_000_000_000
    assert abs(to_sec(stamp) - t) <= 1e-9 + abs(t) * 1e-15


def test_no_other_copy_of_the_stamp_conversion():
    """One place converts seconds -> Time: no node module builds a Time from a split of its own."""
    import pathlib
    import re

    src = pathlib.Path(__file__).resolve().parents[2] / "src"
    offenders = []
    for path in src.rglob("*node*.py"):
        text = path.read_text()
        if re.search(r"^def _?(time_msg|stamp|to_stamp)\(", text, re.MULTILINE):
            offenders.append(str(path.relative_to(src)))
    assert not offenders, f"own seconds -> Time conversions in {offenders}: use hexo_common.timeconv.to_stamp"
