"""Assemble one ROS message from several CAN frames (joint state from 8 frames, IMU from 3, ...).

The rule ("complete set"): a message is emitted when EVERY slot (e.g. each joint's encoder frame
and torque frame) has received a valid frame since the previous emission. The message carries the
latest valid value of each slot and is stamped with the receive time of the frame that completed
the set. A slot that updates twice before the set completes is overwritten by the newer value
(counted in `overwrites`), which absorbs the clock drift between independent drive nodes: the
output rate is that of the slowest slot and no value in a message is older than about one cycle.

A dead or invalid slot stops the output altogether (why not a trigger frame with staleness limits:
docs/decisions.md, "Joint states from a complete set of frames"). Invalid frames never reach
`update` (the codec rejects them first).
"""
from __future__ import annotations

from typing import Hashable, Iterable


class SetAssembler:
    """Collect values per slot; `update` returns {slot: value} when the set is complete."""

    def __init__(self, slots: Iterable[Hashable]):
        self.slots = tuple(slots)
        if not self.slots:
            raise ValueError("a SetAssembler needs at least one slot")
        self._index = {s: i for i, s in enumerate(self.slots)}
        self._values = [None] * len(self.slots)
        self._fresh = [False] * len(self.slots)
        self._missing = len(self.slots)
        self.emitted = 0
        self.overwrites = 0

    def update(self, slot: Hashable, value) -> list | None:
        """Store `value` for `slot`; return the list of values in slot order if the set completed."""
        i = self._index[slot]
        self._values[i] = value
        if self._fresh[i]:
            self.overwrites += 1
            return None
        self._fresh[i] = True
        self._missing -= 1
        if self._missing:
            return None
        self._fresh = [False] * len(self.slots)
        self._missing = len(self.slots)
        self.emitted += 1
        return list(self._values)

    def reset(self) -> None:
        """Forget partial sets (after a bus reopen, values from before must not mix with new ones)."""
        self._fresh = [False] * len(self.slots)
        self._missing = len(self.slots)
