"""One gait event of one leg (heel strike or toe-off), the record every detector emits.

Shared by the detectors (:mod:`.gait_event_detection`), the cycle validation
(:mod:`.cycle_validation`), the segmentation into cycles (:mod:`.cycle_segmentation`) and the
phase estimator (:mod:`.gait_phase`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from hexo_common.joints import LEGS

HEEL_STRIKE = "heel_strike"
TOE_OFF = "toe_off"


@dataclass(frozen=True)
class GaitEvent:
    """One detected gait event of one leg.

    ``time`` is the estimated instant of the event (s); ``detected_at`` the time of the sample at
    which the detector could decide (``detected_at - time`` is the detection latency).
    ``accepted``: the event is plausible (a heel strike re-anchors the phase). ``cycle_valid``:
    for an accepted heel strike, the cycle it closes (previous accepted strike -> this one) is a
    plausible full cycle usable for learning/adaptation. ``reason`` explains any rejection or
    invalid cycle ("" otherwise). ``cycle_duration`` (s) is the time since the previous accepted
    heel strike (NaN for the first strike and for toe-offs)."""

    time: float
    leg: str
    type: str
    accepted: bool = True
    cycle_valid: bool = False
    reason: str = ""
    cycle_duration: float = math.nan
    detected_at: float = math.nan
    source: str = ""

    @property
    def is_heel_strike(self) -> bool:
        return self.type == HEEL_STRIKE



def check_leg(leg: str) -> str:
    """``leg`` itself when it is one of hexo_common.joints.LEGS ("left", "right"); ValueError otherwise."""
    if leg not in LEGS:
        raise ValueError(f"leg must be one of {LEGS}, got {leg!r}")
    return leg


def require_positive(name: str, value: float) -> float:
    """``value`` as a float when it is finite and > 0; ValueError naming ``name`` otherwise."""
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be a finite positive number, got {value!r}")
    return value
