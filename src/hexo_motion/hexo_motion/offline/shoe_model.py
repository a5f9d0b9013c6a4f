"""The synthetic sensing-shoe model of the importer: heel and forefoot forces from stance intervals.

The real data sets carry contact or heel-strike labels but no shoe forces; :func:`shoe_forces`
turns the labelled stance intervals into the forces a sensing shoe would measure, so the bags feed
the same force-based event detection as the live graph.
"""
from __future__ import annotations

import numpy as np
from hexo_common.joints import LEGS

FIRST_CONTACT_LOAD = 0.01      # fraction of body weight on the first contact sample


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def shoe_forces(t, stance: dict, body_weight_n: float, ramp_fraction: float = 0.1) -> np.ndarray:
    """Heel and forefoot normal forces (N) of both feet, (len(t), 4): [lh, lf, rh, rf].

    ``t``: (n,) sample times (s), increasing; ``stance``: leg ("left"/"right") -> (k, 2) [heel
    strike, toe-off] times (s), -inf/+inf for a stance cut by the recording (a missing leg: no
    stance); ``body_weight_n``: N.

    Per foot, within each stance [heel strike, toe-off): weight w(t) ramps linearly 0 -> 1 over
    the first ``ramp_fraction`` of the stance (loading response) and 1 -> 0 over the last (pre-
    swing); the body weight is shared as share = w / max(1, w_L + w_R), so in double support the
    load moves from the trailing to the leading foot and never exceeds the body weight. The
    centre of pressure rolls from heel to forefoot: heel part 1 - smoothstep((tau - 0.1) / 0.5)
    over the stance fraction tau (heel only in the first 10 %, forefoot only after 60 %). A
    stance that started before the recording is loaded from its first sample. The onset of load
    is at the heel strike, so a threshold detector finds the strike within ~0.05 ramp lengths;
    the first contact sample carries FIRST_CONTACT_LOAD (1 %) of the weight, so a foot's load is
    > 0 exactly on its contact samples (the labels survive the conversion)."""
    t = np.asarray(t, dtype=float)
    w = {}
    heel_part = {}
    for leg in LEGS:
        iv = np.asarray(stance.get(leg, np.zeros((0, 2))), dtype=float).reshape(-1, 2)
        wl = np.zeros(t.shape)
        hp = np.ones(t.shape)
        finite = iv[np.isfinite(iv).all(axis=1)]
        typical = float(np.median(finite[:, 1] - finite[:, 0])) if len(finite) else 0.6
        for hs, to in iv:
            if not np.isfinite(to):
                to = t[-1] + typical if t.size else typical
            open_start = not np.isfinite(hs)
            hs_eff = to - typical if open_start else hs
            dur = max(to - hs_eff, 1e-6)
            r = ramp_fraction * dur
            a = np.searchsorted(t, hs_eff if not open_start else -np.inf, side="left")
            b = np.searchsorted(t, to, side="left")
            if b <= a:
                continue
            ts = t[a:b]
            up = np.ones(ts.shape) if open_start else np.clip((ts - hs_eff) / r, FIRST_CONTACT_LOAD, 1.0)
            down = np.clip((to - ts) / r, 0.0, 1.0)
            wl[a:b] = np.maximum(wl[a:b], up * down)
            tau = (ts - hs_eff) / dur
            hp[a:b] = 1.0 - _smoothstep((tau - 0.1) / 0.5)
        w[leg], heel_part[leg] = wl, hp
    total = np.maximum(1.0, w["left"] + w["right"])
    out = np.empty(t.shape + (4,))
    for k, leg in enumerate(LEGS):
        load = body_weight_n * w[leg] / total
        out[:, 2 * k] = load * heel_part[leg]
        out[:, 2 * k + 1] = load * (1.0 - heel_part[leg])
    return out
