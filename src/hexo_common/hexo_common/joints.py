"""Joint-name and leg conventions shared by the packages: a joint's leg is the prefix of its name.

The one leg vocabulary is :data:`LEGS` ("left", "right"): topics, dictionaries keyed by leg,
results files. :data:`LEG_LABEL` is the short form a table or figure prints ("L", "R").
"""
from __future__ import annotations

LEGS = ("left", "right")
LEG_LABEL = {"left": "L", "right": "R"}


def leg_of(joint: str) -> str:
    """The leg ("left"/"right") of a joint, from its name's prefix (e.g. "left_knee" -> "left").

    Raises ValueError naming the joint when its name starts with neither leg."""
    for leg in LEGS:
        if joint.startswith(leg):
            return leg
    raise ValueError(f"cannot tell the leg of joint {joint!r} (joint names must start with 'left' or 'right')")


def leg_joints(joint_names) -> dict[str, list[int]]:
    """The indices into `joint_names` of each leg's joints, in LEGS order; a leg without joints is
    left out. Raises ValueError (from `leg_of`) for a joint without a leg prefix."""
    legs = [leg_of(j) for j in joint_names]
    return {leg: idx for leg in LEGS if (idx := [k for k, lg in enumerate(legs) if lg == leg])}
