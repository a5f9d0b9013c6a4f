"""Numbering one leg's gait cycles by its accepted heel strikes, and counting its events.

The gait-phase node stamps every heel strike it publishes with the cycle it closes and reports
the counts in /diagnostics; a fresh detector after a time jump keeps counting (the numbers never
repeat within a run, so the adapter cannot mistake a new cycle for an old one).
"""
from __future__ import annotations

from dataclasses import dataclass

from .gait_event import HEEL_STRIKE, GaitEvent


@dataclass
class CycleCounter:
    """One leg's counts. `cycle_index`: accepted heel strikes so far (the first opens cycle 1);
    `invalid_cycles`: accepted strikes after the first that close an unusable cycle."""

    cycle_index: int = 0
    heel_strikes: int = 0
    toe_offs: int = 0
    rejected_events: int = 0
    invalid_cycles: int = 0

    def count(self, event: GaitEvent) -> int:
        """Count `event`; returns the cycle index it carries: for a heel strike the index after
        it (accepted) or the current one (rejected), 0 for a toe-off."""
        if not event.accepted:
            self.rejected_events += 1
        if event.type != HEEL_STRIKE:
            self.toe_offs += int(event.accepted)
            return 0
        if event.accepted:
            self.cycle_index += 1
            self.heel_strikes += 1
            if not event.cycle_valid and self.cycle_index > 1:
                self.invalid_cycles += 1
        return self.cycle_index


def total_counts(counters) -> dict[str, int]:
    """Event counts summed over legs (`counters`: CycleCounter per leg): heel_strikes, toe_offs,
    rejected_events, invalid_cycles."""
    keys = ("heel_strikes", "toe_offs", "rejected_events", "invalid_cycles")
    return {k: sum(getattr(c, k) for c in counters) for k in keys}
