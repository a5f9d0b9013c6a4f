"""Gait events -> gait cycles (heel strike to heel strike of one leg), and event times.

The offline segmentation (learning, evaluation) with the same verdicts the live node uses: a
cycle's validity is the ``cycle_valid`` the :class:`~.cycle_validation.StrikeValidator` gave the
strike that closes it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Optional

import numpy as np

from .gait_event import TOE_OFF, GaitEvent


@dataclass(frozen=True)
class Cycle:
    """One heel strike -> heel strike span of one leg (``end`` exclusive), with its verdict."""

    leg: str
    start: float
    end: float
    valid: bool
    reason: str

    @property
    def duration(self) -> float:
        return self.end - self.start


def cycles_from_events(events: Iterable[GaitEvent], leg: Optional[str] = None) -> list[Cycle]:
    """Cycles between consecutive accepted heel strikes, valid as judged by the validator.

    This is the offline segmentation (learning, evaluation) with the same verdicts the live node
    uses: a cycle is usable when the strike closing it has ``cycle_valid``; otherwise ``reason``
    says why (missed strike, pause, ...). Data before the first and after the last accepted strike
    is a partial cycle and not returned."""
    out: list[Cycle] = []
    last: dict[str, GaitEvent] = {}
    for e in sorted((e for e in events if e.is_heel_strike and e.accepted and (leg is None or e.leg == leg)),
                    key=lambda e: e.time):
        prev = last.get(e.leg)
        if prev is not None:
            out.append(Cycle(e.leg, prev.time, e.time, bool(e.cycle_valid),
                             "" if e.cycle_valid else (e.reason or "cycle not validated")))
        last[e.leg] = e
    return out


def heel_strikes(events: Iterable[GaitEvent], accepted_only: bool = True) -> np.ndarray:
    """Times of the (accepted) heel strikes in ``events``."""
    return np.array([e.time for e in events if e.is_heel_strike and (e.accepted or not accepted_only)])


def toe_offs(events: Iterable[GaitEvent], accepted_only: bool = True) -> np.ndarray:
    return np.array([e.time for e in events if e.type == TOE_OFF and (e.accepted or not accepted_only)])

