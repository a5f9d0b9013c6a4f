"""How well a reference followed the wearer, cycle by cycle (the numbers of the paper's Table 3).

Per gait cycle c (heel strike to heel strike of one leg) and joint j:

    R_cj = sqrt(mean_t (q_ref_j(t) - q_j(t))^2)        (paper Eq. 14, on the samples of the cycle)

with the reference interpolated to the measurement times. From the series R_1, R_2, ...: before,
after and the convergence cycle as DEFINITIONS says; one definition for the live demo and the
offline evaluation (offline.evaluate uses it too).
"""
from __future__ import annotations

import math

import numpy as np

AFTER_WINDOW = 5
CONV_WINDOW = 3
CONV_TOLERANCE = 0.10
CONV_ABSOLUTE = 0.01        # rad

DEFINITIONS = {
    "R": "Eq. 14 RMSE (rad) of the reference in effect during a cycle (weights after all earlier "
         "updates) against the measured cycle",
    "before": "R of the first usable cycle (the offline model / initial DMP, before any update)",
    "after": f"median R over the last {AFTER_WINDOW} usable cycles",
    "convergence": (f"first cycle with R <= after + max({CONV_TOLERANCE:.0%} of after, {CONV_ABSOLUTE} rad, "
                    f"3 x robust sigma of R over the second half of the walk) from which the running median "
                    f"of R over {CONV_WINDOW} cycles stays in that band to the end of the walk "
                    f"('-' = never or fewer than {AFTER_WINDOW + 1} cycles)"),
    "update_time": "median computation time of one update (ms)",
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


def series_summary(r) -> dict:
    """before / after / convergence cycle / improvement of one joint's R series (DEFINITIONS).

    Why the band is not a plain percentage: every step of a person differs, so R keeps
    fluctuating after convergence; a purely relative band called a real NONAN walk converged at
    cycle 32 that visibly converged at cycle 3. The band therefore also admits 0.01 rad and three
    robust standard deviations of the walk's own late R."""
    r = np.asarray(r, dtype=float)
    r = r[~np.isnan(r)]
    n = r.size
    if n == 0:
        return {"before": math.nan, "after": math.nan, "convergence_cycle": None, "improvement": math.nan,
                "cycles": 0}
    before = float(r[0])
    after = float(np.median(r[-AFTER_WINDOW:])) if n > 1 else math.nan
    conv = None
    if n > AFTER_WINDOW:
        tail = r[n // 2:]
        sigma = 1.4826 * float(np.median(np.abs(tail - np.median(tail))))
        level = after + max(CONV_TOLERANCE * after, CONV_ABSOLUTE, 3.0 * sigma)
        smooth = np.array([np.median(r[c:c + CONV_WINDOW]) for c in range(n - CONV_WINDOW + 1)])
        above = np.flatnonzero(smooth > level)
        start = 0 if above.size == 0 else int(above[-1]) + 1      # windows from here stay in the band
        inside = [c for c in range(start, smooth.size) if r[c] <= level]
        conv = inside[0] + 1 if inside else None
    return {"before": before, "after": after, "convergence_cycle": conv,
            "improvement": (before - after) / before if before > 0 else math.nan, "cycles": int(n)}
