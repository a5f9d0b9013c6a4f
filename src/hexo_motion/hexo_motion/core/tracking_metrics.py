"""How well a reference followed the wearer, cycle by cycle (the numbers of the paper's Table 3).

Per gait cycle c (heel strike to heel strike of one leg) and joint j:

    R_cj = sqrt(mean_t (q_ref_j(t) - q_j(t))^2)        (paper Eq. 14, on the samples of the cycle)

with the reference interpolated to the measurement times. From the series R_1, R_2, ...:

* before adaptation  = R_1 (the first complete cycle, against the offline model);
* after adaptation   = median of the last `tail` cycles (robust to the step-to-step
                       variability the paper mentions: "the error must fluctuate");
* convergence cycle  = the first cycle c from which every later R stays at most
                       (1 + `tolerance`) times the final level; 1-based like the paper's "3rd cycle".
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFINITIONS = {
    "before": "R (Eq. 14) of the offline model on the first complete gait cycle (walked before any update)",
    "after": "median R of the last {tail} cycles",
    "convergence": "first cycle (1-based) from which every later cycle's R stays <= (1 + {tolerance:g}) x 'after'",
}


def per_cycle_rmse(ref_t, ref_q, meas_t, meas_q, strikes) -> np.ndarray:
    """(C, J) R of each cycle between consecutive `strikes` (s). Cycles without samples are NaN."""
    ref_t, meas_t = np.asarray(ref_t, float), np.asarray(meas_t, float)
    ref_q = np.asarray(ref_q, float).reshape(ref_t.size, -1)
    meas_q = np.asarray(meas_q, float).reshape(meas_t.size, -1)
    if ref_q.shape[1] != meas_q.shape[1]:
        raise ValueError(f"reference has {ref_q.shape[1]} joints, measurement {meas_q.shape[1]}")
    strikes = np.sort(np.asarray(strikes, float))
    out = np.full((max(strikes.size - 1, 0), ref_q.shape[1]), np.nan)
    if ref_t.size < 2:
        return out
    for c, (a, b) in enumerate(zip(strikes[:-1], strikes[1:])):
        sel = (meas_t >= a) & (meas_t < b) & (meas_t >= ref_t[0]) & (meas_t <= ref_t[-1])
        if sel.sum() < 2:
            continue
        ref_at = np.column_stack([np.interp(meas_t[sel], ref_t, ref_q[:, j]) for j in range(ref_q.shape[1])])
        out[c] = np.sqrt(np.mean((ref_at - meas_q[sel]) ** 2, axis=0))
    return out


def convergence_cycle(r: np.ndarray, final: float, tolerance: float) -> int:
    """1-based first cycle from which every R is <= (1 + tolerance) * final (NaN cycles skipped)."""
    r = np.asarray(r, float)
    ok = ~(r > (1.0 + tolerance) * final)          # NaN counts as ok (no evidence against)
    for c in range(r.size):
        if ok[c:].all():
            return c + 1
    return r.size


@dataclass
class AdaptationSummary:
    before: np.ndarray          # (J,) R of cycle 1
    after: np.ndarray           # (J,) median R of the last `tail` cycles
    convergence: np.ndarray     # (J,) 1-based cycle
    cycles: int


def summarize(r: np.ndarray, tail: int = 5, tolerance: float = 0.2) -> AdaptationSummary:
    """Table-3 numbers from a (C, J) per-cycle R series (see the module docstring)."""
    r = np.asarray(r, float)
    valid = r[~np.isnan(r).all(axis=1)]
    if valid.shape[0] < 2:
        raise ValueError(f"need at least 2 complete cycles to summarise adaptation, got {valid.shape[0]}")
    after = np.nanmedian(valid[-tail:], axis=0)
    conv = np.array([convergence_cycle(valid[:, j], after[j], tolerance) for j in range(valid.shape[1])])
    return AdaptationSummary(valid[0], after, conv, valid.shape[0])
