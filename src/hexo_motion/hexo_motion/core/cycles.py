"""Gait cycles -> gait phase z in [0, 1): splitting a recording at heel strikes, phasing cycles of
different sample counts, and resampling a cycle to E uniform phase steps.

Endpoint convention (used by ProMP.fit's default): a cycle runs from one heel strike up to, but
NOT including, the next one. Its T samples get z = arange(T) / T: the heel strike is z = 0 and the
last sample is z = (T - 1) / T. The next heel strike is z = 1, which the periodic basis treats as
z = 0 of the following cycle; including it would weight the heel-strike posture twice. A cycle
that does contain the closing heel strike as its last sample is "closed": pass ``closed=True``
and that sample is dropped (its phase would be exactly 1).

Samples before the first and after the last heel strike are partial cycles and are discarded by
:func:`split_cycles`.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np


def uniform_phase(num_samples: int) -> np.ndarray:
    """z = arange(T) / T for an open cycle of T uniformly timed samples (heel strike at z = 0)."""
    n = int(num_samples)
    if n != num_samples or n < 1:
        raise ValueError(f"a cycle needs a positive integer number of samples, got {num_samples!r}")
    return np.arange(n) / n


def phase_from_times(times, t_start: float, t_end: float) -> np.ndarray:
    """z = (t - t_start) / (t_end - t_start) for non-uniformly timed samples of one cycle whose heel
    strikes are at t_start and t_end (seconds). Samples must lie in [t_start, t_end)."""
    t = np.asarray(times, dtype=float)
    if not (np.isfinite(t_start) and np.isfinite(t_end)) or t_end <= t_start:
        raise ValueError(f"cycle end {t_end!r} must be after its start {t_start!r}")
    if t.ndim != 1 or not np.all(np.isfinite(t)):
        raise ValueError("times must be a 1-D array of finite values")
    if t.size and (t.min() < t_start or t.max() >= t_end):
        raise ValueError(f"sample times must lie in [{t_start}, {t_end}) (the closing heel strike "
                         f"belongs to the next cycle), got [{t.min()}, {t.max()}]")
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("sample times must be strictly increasing")
    return (t - t_start) / (t_end - t_start)


def heel_strike_indices(heel_strikes, num_samples: int) -> np.ndarray:
    """Heel-strike sample indices from a 0/1 (or bool) column of length ``num_samples`` (1 on the
    first contact sample), or increasing indices passed through after checking."""
    hs = np.asarray(heel_strikes)
    if hs.ndim != 1:
        raise ValueError(f"heel strikes must be 1-D, got shape {hs.shape}")
    is_mask = hs.dtype == bool or (hs.size == num_samples and np.all((hs == 0) | (hs == 1)))
    if is_mask:
        if hs.size != num_samples:
            raise ValueError(f"heel-strike column has {hs.size} samples, values have {num_samples}")
        return np.flatnonzero(hs.astype(bool))
    idx = hs.astype(int)
    if np.any(idx != hs) or np.any(np.diff(idx) <= 0) or (idx.size and (idx[0] < 0 or idx[-1] > num_samples)):
        raise ValueError("heel-strike indices must be strictly increasing integers inside the recording")
    return idx


def split_cycles(values, heel_strikes, min_samples: int = 2) -> list[np.ndarray]:
    """Open cycles values[hs_k : hs_{k+1}] of a recording (S,) or (S, J).

    ``heel_strikes``: a 0/1 column of length S (1 on the first contact sample) or increasing
    indices. Partial cycles at the ends are dropped; cycles shorter than ``min_samples`` too.
    """
    v = np.asarray(values, dtype=float)
    idx = heel_strike_indices(heel_strikes, v.shape[0])
    return [v[a:b] for a, b in zip(idx[:-1], idx[1:]) if b - a >= min_samples]


def resample_cycle(cycle, num_steps: int, phase=None, closed: bool = False) -> np.ndarray:
    """A cycle (T,) or (T, J) at E = ``num_steps`` uniform phases arange(E) / E.

    Periodic linear interpolation: between the last sample and the next cycle's z = 0 the value
    wraps to the first sample. ``phase`` (T,) for non-uniform samples (default uniform, open);
    ``closed=True`` means the last sample is the closing heel strike and is dropped.
    """
    y = np.asarray(cycle, dtype=float)
    single = y.ndim == 1
    y2 = y[:, None] if single else y
    if y2.ndim != 2 or y2.shape[0] < 1:
        raise ValueError(f"a cycle must have shape (T,) or (T, J) with T >= 1, got {y.shape}")
    if phase is None:
        z = np.arange(y2.shape[0]) / (y2.shape[0] - 1 if closed and y2.shape[0] > 1 else y2.shape[0])
    else:
        z = np.asarray(phase, dtype=float)
        if z.shape != (y2.shape[0],):
            raise ValueError(f"phase has shape {z.shape}, expected ({y2.shape[0]},)")
    if closed:
        if y2.shape[0] < 2:
            raise ValueError("a closed cycle needs at least 2 samples")
        z, y2 = z[:-1], y2[:-1]
    if not (np.all(np.isfinite(z)) and np.all(np.isfinite(y2))):
        raise ValueError("cycle contains NaN or infinite values")
    E = int(num_steps)
    if E != num_steps or E < 1:
        raise ValueError(f"num_steps must be a positive integer, got {num_steps!r}")
    target = np.arange(E) / E
    out = np.column_stack([np.interp(target, z, y2[:, j], period=1.0) for j in range(y2.shape[1])])
    return out[:, 0] if single else out


def cycle_phases(cycles: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Uniform open-cycle phases for each cycle (what ProMP.fit uses by default)."""
    return [uniform_phase(len(c)) for c in cycles]
