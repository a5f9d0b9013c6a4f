"""Staleness is judged per frame: max(stale_timeout, 2.5 x the frame's DBC cycle time)."""
from hexo_can_bridge.health import HealthMonitor
from hexo_can_bridge.protocol import Protocol


def test_a_slow_cyclic_frame_is_not_stale_between_two_of_its_frames():
    protocol = Protocol.load()
    clock = [0.0]
    h = HealthMonitor(protocol, stale_timeout=0.05, clock=lambda: clock[0])
    for name in h.expected:
        h.on_frame(name, None, 0.0)
    # 80 ms later: the 500 Hz encoder frames are stale (> 50 ms), the 10 Hz status frame
    # (period 100 ms, limit 250 ms) is not.
    stale = set(h.stale_frames(0.08))
    assert "JOINT_ENC_LH" in stale
    assert "EXO_STATUS" not in stale
    assert protocol.cycle_time("EXO_STATUS") == 0.1
    assert "EXO_STATUS" in set(h.stale_frames(0.26))
