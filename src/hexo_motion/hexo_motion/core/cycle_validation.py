"""Plausibility of heel-strike candidates and of the gait cycles they close (one leg).

:class:`StrikeValidator` decides whether a heel-strike candidate is plausible and whether the
cycle it closes is usable. Rejections carry a reason:

* a strike inside the refractory time of the previous one (a bounce, a double strike),
* a cycle shorter than ``min_cycle_s`` or much shorter than the recent median (spurious strike),
* a cycle longer than ``max_cycle_s`` (walking paused) or about twice the recent median (a
  strike was missed): the strike is real and re-anchors the phase, but the cycle is flagged
  ``cycle_valid=False`` so nothing learns from a bogus double-length cycle.

Every detector of :mod:`.gait_event_detection` judges its strikes with one.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .gait_event import require_positive


@dataclass
class StrikeValidator:
    """Plausibility of heel-strike candidates and of the cycles they close (one leg).

    Duration bounds are physiological, not fitted: walking strides run from ~0.8 s (fast) to
    ~2.5 s (slow pathological gait); ``min_cycle_s``/``max_cycle_s`` leave margin on both sides.
    Relative bounds (``short_ratio``, ``missed_ratio``) use the median of the last ``history``
    valid cycles, which one bad cycle cannot move, and apply only once ``ratio_min_cycles`` valid
    cycles back it (one long gait-initiation cycle must not make normal ones look spurious).
    Thresholds: a missed strike doubles the cycle (2x), so 1.6x flags it while leaving room for
    real stride-to-stride variability (a few %); 0.6x catches a spurious mid-cycle strike (~0.5x).
    A sustained cadence change (``regime_change_cycles`` consecutive out-of-ratio
    cycles that agree with each other within ``regime_tolerance``) is accepted as a new regime
    rather than rejected forever."""

    refractory_s: float = 0.3
    min_cycle_s: float = 0.4
    max_cycle_s: float = 3.0
    missed_ratio: float = 1.6
    short_ratio: float = 0.6
    history: int = 5
    regime_change_cycles: int = 2
    regime_tolerance: float = 0.2
    ratio_min_cycles: int = 3
    last_strike: Optional[float] = field(default=None, init=False)
    _valid: deque[float] = field(init=False, repr=False)  # set in __post_init__ (maxlen=history)
    _odd: list = field(default_factory=list, init=False, repr=False)

    def __post_init__(self):
        for name in ("refractory_s", "min_cycle_s", "max_cycle_s", "missed_ratio", "short_ratio",
                     "regime_tolerance"):
            require_positive(name, getattr(self, name))
        if not self.min_cycle_s < self.max_cycle_s:
            raise ValueError(f"min_cycle_s ({self.min_cycle_s}) must be below "
                             f"max_cycle_s ({self.max_cycle_s})")
        if self.short_ratio >= 1.0 or self.missed_ratio <= 1.0:
            raise ValueError("short_ratio must be < 1 and missed_ratio > 1")
        if int(self.history) < 1:
            raise ValueError(f"history must be >= 1, got {self.history!r}")
        if not 1 <= int(self.ratio_min_cycles) <= int(self.history):
            raise ValueError(f"ratio_min_cycles must be in [1, history], got {self.ratio_min_cycles!r}")
        self._valid = deque(maxlen=int(self.history))

    @property
    def median_cycle(self) -> float:
        """Median of the recent valid cycle durations (NaN before the first one)."""
        return float(np.median(self._valid)) if self._valid else math.nan

    def _reference_cycle(self) -> float:
        """The median the relative checks use: only once ``ratio_min_cycles`` cycles back it, so a
        single odd cycle (gait initiation after a short stop) cannot make normal ones look wrong."""
        return self.median_cycle if len(self._valid) >= self.ratio_min_cycles else math.nan

    def reset(self) -> None:
        self.last_strike = None
        self._valid.clear()
        self._odd.clear()

    def check(self, t: float) -> tuple[bool, bool, float, str]:
        """Judge a heel-strike candidate at time t: (accepted, cycle_valid, cycle_duration, reason).

        Updates the state (anchor, recent cycles) as a side effect when the strike is accepted."""
        if self.last_strike is None:
            self.last_strike = t
            return True, False, math.nan, "first strike: no previous cycle"
        dt = t - self.last_strike
        med = self._reference_cycle()
        if dt < self.refractory_s:
            return False, False, dt, (f"double strike {dt * 1e3:.0f} ms after the previous one "
                                      f"(inside the {self.refractory_s * 1e3:.0f} ms refractory time)")
        if dt < self.min_cycle_s:
            return False, False, dt, f"cycle {dt:.3f} s shorter than the minimum {self.min_cycle_s:.3f} s"
        if math.isfinite(med) and dt < self.short_ratio * med:
            if self._regime_change(dt):
                return self._accept(t, dt, True, f"cadence change accepted: {dt:.3f} s cycles")
            return False, False, dt, (f"cycle {dt:.3f} s is {dt / med:.2f}x the recent median "
                                      f"{med:.3f} s: spurious strike")
        if dt > self.max_cycle_s:
            self._odd.clear()
            return self._accept(t, dt, False, f"cycle {dt:.3f} s longer than the maximum "
                                              f"{self.max_cycle_s:.3f} s (walking paused or started)")
        if math.isfinite(med) and dt > self.missed_ratio * med:
            if self._regime_change(dt):
                return self._accept(t, dt, True, f"cadence change accepted: {dt:.3f} s cycles")
            return self._accept(t, dt, False, (f"cycle {dt:.3f} s is {dt / med:.2f}x the recent "
                                               f"median {med:.3f} s: a strike was probably missed"))
        self._odd.clear()
        return self._accept(t, dt, True, "")

    def _accept(self, t, dt, valid, reason):
        self.last_strike = t
        if valid:
            self._valid.append(dt)
        return True, valid, dt, reason

    def _regime_change(self, dt: float) -> bool:
        """Track consecutive out-of-ratio cycles; True when they agree: a real cadence change."""
        if self._odd and abs(dt - self._odd[-1]) > self.regime_tolerance * self._odd[-1]:
            self._odd.clear()
        self._odd.append(dt)
        if len(self._odd) >= self.regime_change_cycles:
            self._valid.clear()
            self._valid.extend(self._odd[:-1])
            self._odd.clear()
            return True
        return False

