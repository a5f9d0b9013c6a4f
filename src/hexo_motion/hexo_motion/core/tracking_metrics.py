"""How well a reference followed the wearer, cycle by cycle (the numbers of the paper's Table 3).

Per gait cycle c (heel strike to heel strike of one leg) and joint j:

    R_cj = sqrt(mean_t (q_ref_j(t) - q_j(t))^2)        (paper Eq. 14, on the samples of the cycle)

with the reference interpolated to the measurement times. From the series R_1, R_2, ...: before,
after and the convergence cycle as DEFINITIONS says; one definition for the live demo and the
offline evaluation (offline.evaluate uses it too).
"""
from __future__ import annotations

import math
from typing import Any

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


def _as_rows(t: np.ndarray, q, other=None) -> np.ndarray:
    """`q` as (t.size, J); J from q's own shape, else from `other` (for an empty q)."""
    q = np.asarray(q, float)
    if q.ndim == 2 and q.shape[0] == t.size:
        return q
    if q.size == 0:
        joints = other.shape[1] if other is not None and other.ndim == 2 else 0
        if t.size:
            raise ValueError(f"{t.size} time stamps but no positions")
        return np.zeros((0, q.shape[1] if q.ndim == 2 else joints))
    if q.size % max(t.size, 1) or t.size == 0:
        raise ValueError(f"{q.size} positions do not fit {t.size} time stamps")
    return q.reshape(t.size, -1)


def per_cycle_rmse(ref_t, ref_q, meas_t, meas_q, strikes) -> np.ndarray:
    """(C, J) R of each cycle between consecutive `strikes` (s). Cycles without samples are NaN.

    Empty in, empty out: no strikes (or one) -> (0, J); no reference or no measurement (e.g. every
    reference of a walk was held and filtered out) -> every cycle NaN, never an exception. J comes
    from whichever of ref_q/meas_q has a shape (0 when neither does)."""
    ref_t, meas_t = np.asarray(ref_t, float).reshape(-1), np.asarray(meas_t, float).reshape(-1)
    ref_raw, meas_raw = np.asarray(ref_q, float), np.asarray(meas_q, float)
    ref_q = _as_rows(ref_t, ref_raw, meas_raw if meas_raw.size else None)
    meas_q = _as_rows(meas_t, meas_raw, ref_q)
    if ref_q.shape[1] != meas_q.shape[1]:
        if ref_t.size and meas_t.size:
            raise ValueError(f"reference has {ref_q.shape[1]} joints, measurement {meas_q.shape[1]}")
    joints = max(ref_q.shape[1], meas_q.shape[1])
    strikes = np.sort(np.asarray(strikes, float).reshape(-1))
    out = np.full((max(strikes.size - 1, 0), joints), np.nan)
    if ref_t.size < 2 or meas_t.size < 2:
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

    Why the band has a floor and a scatter term: docs/decisions.md, "Before, after, convergence:
    a band with a floor"."""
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


# ------------------------------------------------------------------------------------------------
# What was walked under control (issue 8, item 6): a score is only ever computed from cycles during
# which the drives were commanded by the graph (no safe stop, no held reference). The functions
# below take plain arrays (what the bags or a live listener hold); demo/control.py reads them.

#: Safe-stop reasons (HLC_SAFE_STOP.reason, DBC value table) that are sensor interlocks.
INTERLOCK_REASONS = ("SENSOR_STALE", "SENSOR_FROZEN", "TRACKING_ERROR")
#: The bridge's own stop when it is shut down at the end of a run: the end, not a trip.
END_OF_RUN_REASONS = ("BRIDGE_SHUTDOWN",)
#: A status stream silent for longer than this (s) while the drives were on: control unknown.
STATUS_GAP = 1.0
#: A command stream silent for more than this many periods has paused (rates are not taken across).
PAUSE_PERIODS = 5.0


def drive_episodes(t, off, reason, walk_end: float = math.inf, status_gap: float = STATUS_GAP) -> dict[str, Any]:
    """Safe stops and operator resets from a status stream (/hexo/status, sorted or not).

    ``off[i]`` is True when sample i says the drives are not commanded by the graph (the bridge's
    safe_stop_active, or the ARM in SAFE_STOP/FAULT); ``reason[i]`` is its reason name.

    * Before the first sample with ``off`` False the drives were never enabled (the bridge starts
      stopped until an operator reset): not a safe stop, but not under control either.
    * Every later on -> off transition is a safe stop with the reason of its first off sample,
      unless it is the run's end (reason in END_OF_RUN_REASONS, or its first off sample comes
      after ``walk_end``, e.g. the sensors going stale because the simulator finished): those are
      listed in ``after_walk`` and not counted.
    * Every off -> on transition is an operator reset (the bridge never resumes on its own).

    Returns ``enabled_at`` (time of the first on sample or None), ``resets``, ``stops`` (list of
    {"t": first off sample, "reason"}), ``after_walk``, ``status_gaps`` (silences > status_gap while
    on) and ``intervals``: [(a, b, label)] during which the drives were not (known to be) under
    control; an interval starts at the last ON sample before a stop (the stop happened somewhere
    after it) and ends at the first ON sample after it (inf if never)."""
    t = np.asarray(t, float).reshape(-1)
    off = np.asarray(off, bool).reshape(-1)
    reason = list(reason)
    if not (t.size == off.size == len(reason)):
        raise ValueError(f"status stream: {t.size} stamps, {off.size} states, {len(reason)} reasons")
    order = np.argsort(t, kind="stable")
    t, off, reason = t[order], off[order], [reason[i] for i in order]
    out: dict[str, Any] = {"enabled_at": None, "resets": 0, "stops": [], "after_walk": [], "status_gaps": 0,
                           "intervals": []}
    if t.size == 0:
        out["intervals"].append((-math.inf, math.inf, "no status recorded"))
        return out
    on = np.flatnonzero(~off)
    if on.size == 0:
        out["intervals"].append((-math.inf, math.inf, "drives never enabled"))
        return out
    first = int(on[0])
    out["enabled_at"] = float(t[first])
    out["resets"] = int(first > 0)          # a stream that starts ON saw no reset
    out["intervals"].append((-math.inf, float(t[first]), "before the drives were enabled"))
    i = first
    while i + 1 < t.size:
        j = i + 1
        if not off[j]:
            if t[j] - t[i] > status_gap:
                out["status_gaps"] += 1
                out["intervals"].append((float(t[i]), float(t[j]), "no status (control unknown)"))
            i = j
            continue
        # on (i) -> off (j): a stop; find its end
        k = j
        while k < t.size and off[k]:
            k += 1
        end = float(t[k]) if k < t.size else math.inf
        stop = {"t": float(t[j]), "reason": reason[j] or "UNKNOWN"}
        if stop["reason"] in END_OF_RUN_REASONS or t[j] > walk_end:
            out["after_walk"].append(stop)
            label = "after the walk"
        else:
            out["stops"].append(stop)
            label = f"safe stop ({stop['reason']})"
        out["intervals"].append((float(t[i]), end, label))
        if k < t.size:
            out["resets"] += 1
        i = k if k < t.size else t.size - 1
        if k >= t.size:
            break
    if not off[-1] and math.isfinite(walk_end) and t[-1] < walk_end - status_gap:
        out["status_gaps"] += 1
        out["intervals"].append((float(t[-1]), math.inf, "no status (control unknown)"))
    return out


def stops_text(stops: list, what: str = "stage") -> str:
    """'this stage safe-stopped (4 times: REFERENCE_TIMEOUT x3, SENSOR_STALE)' from [{"reason"}]."""
    from collections import Counter

    counts = Counter(s["reason"] for s in stops)
    reasons = ", ".join(r if n == 1 else f"{r} x{n}" for r, n in counts.most_common())
    n = len(stops)
    return f"this {what} safe-stopped ({n} time{'' if n == 1 else 's'}: {reasons})"


def cycle_exclusions(strikes, intervals, held_t=()) -> list[str]:
    """Per cycle between consecutive `strikes`: "" when it was walked under control, else why not.

    A cycle is excluded when it overlaps any of `intervals` ([(a, b, label)], drive_episodes) or
    contains a held reference sample (times `held_t`). The first matching reason is given."""
    strikes = np.sort(np.asarray(strikes, float).reshape(-1))
    held_t = np.sort(np.asarray(held_t, float).reshape(-1))
    out = []
    for a, b in zip(strikes[:-1], strikes[1:]):
        why = ""
        for lo, hi, label in intervals:
            if lo < b and hi > a:
                why = label
                break
        if not why and held_t.size:
            n = int(np.searchsorted(held_t, b, "left") - np.searchsorted(held_t, a, "left"))
            if n:
                why = f"reference held ({n} samples)"
        out.append(why)
    return out


def commanded_motion(t, q, position_min, position_max, velocity_max, acceleration_max, sequence=None,
                     period: float | None = None, pause_periods: float = PAUSE_PERIODS, rtol: float = 1e-6) -> dict:
    """Worst commanded rate of a position stream and its envelope violations, per joint.

    ``t`` (N,) stamps (s), ``q`` (N, J) commanded positions, limits (J,) each, ``sequence`` (N,)
    publication sequence numbers as recorded (0/None = unknown). The period T is ``period`` or
    the median stamp spacing of consecutive samples. For consecutive samples k-1, k:

    * n_k = number of periods between them: the sequence difference (a message the recorder
      missed is not taken as a step), or stamp gap / T when the stream paused (gap > pause_periods T);
      else 1 (stamps jitter; the envelope's bound is per sample).
    * velocity_k = |q_k - q_{k-1}| / (n_k T); a violation when > velocity_max (1 + rtol).
    * acceleration_k = |q_{k+1} - 2 q_k + q_{k-1}| / T^2, only where n_k = n_{k+1} = 1; a
      violation when > acceleration_max (1 + rtol).
    * position violations: samples outside [position_min, position_max]; non-finite samples are
      counted apart (and as violations).

    Returns lists per joint: max_velocity, max_acceleration, velocity_violations,
    acceleration_violations, position_violations, nonfinite; and samples, period, missed
    (messages the recording lacks), pauses."""
    t = np.asarray(t, float).reshape(-1)
    q = _as_rows(t, q)
    lims = [np.broadcast_to(np.asarray(x, float), (q.shape[1],)) for x in
            (position_min, position_max, velocity_max, acceleration_max)]
    pmin, pmax, vmax, amax = lims
    joints = q.shape[1]
    zeros = [0] * joints
    res = {"samples": int(t.size), "period": math.nan, "missed": 0, "pauses": 0,
           "max_velocity": [0.0] * joints, "max_acceleration": [0.0] * joints,
           "velocity_violations": list(zeros), "acceleration_violations": list(zeros),
           "position_violations": list(zeros), "nonfinite": list(zeros),
           "velocity_max": vmax.tolist(), "acceleration_max": amax.tolist(),
           "position_min": pmin.tolist(), "position_max": pmax.tolist()}
    if t.size == 0:
        return res
    order = np.argsort(t, kind="stable")
    t, q = t[order], q[order]
    finite = np.isfinite(q)
    res["nonfinite"] = (~finite).sum(axis=0).astype(int).tolist()
    res["position_violations"] = (((q < pmin) | (q > pmax)) | ~finite).sum(axis=0).astype(int).tolist()
    if t.size < 2:
        return res
    gaps = np.diff(t)
    seq = None if sequence is None else np.asarray(sequence, np.int64).reshape(-1)[order]
    if seq is not None and (seq.size != t.size or not np.any(seq)):
        seq = None
    if seq is not None:
        dseq = np.diff(seq) % (1 << 32)                   # the recorder keeps 32 bits
        dseq = np.where(dseq == 0, 1, dseq)
    else:
        dseq = np.ones(gaps.size, np.int64)
    if period is None:
        consecutive = gaps[(dseq == 1) & (gaps > 0)]
        period = float(np.median(consecutive)) if consecutive.size else float(np.median(gaps[gaps > 0])) \
            if np.any(gaps > 0) else math.nan
    res["period"] = float(period)
    if not (period > 0):
        return res
    n = dseq.astype(float)
    paused = gaps > pause_periods * period
    n = np.where(paused, np.maximum(n, gaps / period), n)
    res["missed"] = int((dseq - 1).sum())
    res["pauses"] = int(paused.sum())
    dq = np.diff(q, axis=0)
    with np.errstate(invalid="ignore"):
        vel = np.abs(dq) / (n[:, None] * period)
        vel_bad = ~(vel <= vmax * (1 + rtol))                     # NaN counts as a violation
        res["max_velocity"] = np.nanmax(np.where(np.isfinite(vel), vel, np.nan), axis=0, initial=0.0).tolist()
        res["velocity_violations"] = vel_bad.sum(axis=0).astype(int).tolist()
        single = (n == 1) & ~paused
        both = single[:-1] & single[1:]
        if both.any():
            acc = np.abs(dq[1:] - dq[:-1])[both] / period ** 2
            res["max_acceleration"] = np.nanmax(np.where(np.isfinite(acc), acc, np.nan), axis=0, initial=0.0).tolist()
            res["acceleration_violations"] = (~(acc <= amax * (1 + rtol))).sum(axis=0).astype(int).tolist()
    return res


def violations_total(motion: dict) -> int:
    """All envelope violations of a commanded_motion result (must be 0)."""
    return int(sum(motion["velocity_violations"]) + sum(motion["acceleration_violations"])
               + sum(motion["position_violations"]))
