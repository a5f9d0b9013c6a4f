"""Joint-name conventions shared by the packages: a joint's leg is the prefix of its name."""
from __future__ import annotations

LEGS = ("left", "right")


def leg_of(joint: str) -> str | None:
    """"left"/"right" from a joint name's prefix (e.g. "left_knee"), None when it has neither."""
    for leg in LEGS:
        if joint.startswith(leg):
            return leg
    return None
