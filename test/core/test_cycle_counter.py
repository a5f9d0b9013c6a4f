"""Cycle numbering of the gait-phase node's heel strikes (core.cycle_counter)."""
from hexo_motion.core.cycle_counter import CycleCounter, total_counts
from hexo_motion.core.gait_event import HEEL_STRIKE, TOE_OFF, GaitEvent


def test_cycle_counter_numbers_accepted_strikes():
    c = CycleCounter()
    seq = [GaitEvent(1.0, "left", HEEL_STRIKE, accepted=True, cycle_valid=False),     # opens cycle 1
           GaitEvent(1.6, "left", TOE_OFF, accepted=True),
           GaitEvent(2.0, "left", HEEL_STRIKE, accepted=True, cycle_valid=True),
           GaitEvent(2.1, "left", HEEL_STRIKE, accepted=False, reason="refractory"),
           GaitEvent(3.0, "left", HEEL_STRIKE, accepted=True, cycle_valid=False)]
    assert [c.count(e) for e in seq] == [1, 0, 2, 2, 3]
    assert total_counts([c, CycleCounter(heel_strikes=2)]) == {
        "heel_strikes": 5, "toe_offs": 1, "rejected_events": 1, "invalid_cycles": 1}
