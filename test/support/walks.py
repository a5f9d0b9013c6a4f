"""Shared pieces of the offline tests: synthetic walks with known cycles (no real data needed)."""
import math

import numpy as np

from hexo_motion.offline.importer import Walk


def gait_curves(z, hip_amp=0.35, knee_amp=0.55, hip_offset=0.2, knee_offset=0.5, shift=0.0):
    """A smooth periodic hip/knee pair (rad) over phase z, (len(z), 2)."""
    z = np.asarray(z) - shift
    hip = hip_offset + hip_amp * np.cos(2 * np.pi * z) + 0.05 * np.sin(4 * np.pi * z)
    knee = knee_offset + knee_amp * np.sin(2 * np.pi * z - 2.0) + 0.1 * np.cos(4 * np.pi * z)
    return np.column_stack([hip, knee])


def synthetic_walk(name="synthetic_S1_t1", strides=12, stride=1.1, rate=200.0, offset=0.5, seed=0,
                   noise=0.0, **shape) -> Walk:
    """Both legs, the right half a stride later, stance 60 %, known heel strikes at k * stride."""
    rng = np.random.default_rng(seed)
    end = strides * stride
    t = np.arange(0.0, end, 1.0 / rate)
    zl = (t / stride) % 1.0
    zr = (t / stride - offset) % 1.0
    pos = np.column_stack([gait_curves(zl, **shape), gait_curves(zr, **shape)])
    pos += noise * rng.standard_normal(pos.shape)
    k = np.arange(strides)
    stance = {"left": np.column_stack([k, k + 0.6]) * stride}
    rk = np.arange(-1, strides)
    r = np.column_stack([rk + offset, rk + offset + 0.6]) * stride
    r = r[(r[:, 1] > 0) & (r[:, 0] < end)]
    r[r[:, 0] < 0, 0] = -math.inf
    stance["right"] = r
    subject = name.split("_")[1]
    return Walk(name, "synthetic", subject, "synthetic", 1, math.nan, 70.0, t, pos, stance, t, {},
                stride, False, "", "synthetic test walk")
