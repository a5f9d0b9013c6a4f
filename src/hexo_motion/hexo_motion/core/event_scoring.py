"""Scoring detected gait events against reference events (annotations, ground truth).

:func:`match_events` pairs detections with reference events one to one within a tolerance; the
validation bench (``hexo_motion.bench.gait_detection``) and the tests score detectors with it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .gait_event import require_positive


@dataclass(frozen=True)
class EventMatch:
    """Detections matched one-to-one to reference events (greedy by time, within a tolerance)."""

    errors_s: np.ndarray            # detected - reference, per matched pair (s)
    matched_reference: np.ndarray   # indices into the reference times
    matched_detected: np.ndarray    # indices into the detected times
    unmatched_reference: np.ndarray
    unmatched_detected: np.ndarray

    @property
    def mae_s(self) -> float:
        return float(np.mean(np.abs(self.errors_s))) if self.errors_s.size else math.nan


def match_events(detected, reference, tolerance_s: float) -> EventMatch:
    """Pair each reference event with at most one detection within ``tolerance_s``, closest first.

    Sorting all candidate pairs by |error| and taking them greedily gives a one-to-one matching
    that never pairs a detection with a far reference while a closer one is free."""
    d = np.asarray(detected, dtype=float).ravel()
    r = np.asarray(reference, dtype=float).ravel()
    tol = require_positive("tolerance_s", tolerance_s)
    pairs = []
    if d.size and r.size:
        order_d = np.argsort(d, kind="stable")
        ds = d[order_d]
        lo = np.searchsorted(ds, r - tol, side="left")
        hi = np.searchsorted(ds, r + tol, side="right")
        for i in range(r.size):
            for j in range(lo[i], hi[i]):
                pairs.append((abs(ds[j] - r[i]), i, int(order_d[j])))
    pairs.sort()
    used_r: set[int] = set()
    used_d: set[int] = set()
    matched_r: list[int] = []
    matched_d: list[int] = []
    for _, i, j in pairs:
        if i in used_r or j in used_d:
            continue
        used_r.add(i)
        used_d.add(j)
        matched_r.append(i)
        matched_d.append(j)
    mr, md = np.array(matched_r, dtype=int), np.array(matched_d, dtype=int)
    order = np.argsort(mr)
    mr, md = mr[order], md[order]
    return EventMatch(d[md] - r[mr], mr, md,
                      np.setdiff1d(np.arange(r.size), mr), np.setdiff1d(np.arange(d.size), md))

