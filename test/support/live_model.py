"""A ProMP learned from the simulator's three training wearers (their true joint angles, each left
cycle paired with the right cycle that starts during it, E = 100), as the offline learning would
produce from their bags: the model of the closed-loop, operator view, supervisor and
offline-vs-live tests."""
from __future__ import annotations

import pathlib

import numpy as np

from hexo_motion.core import promp_io
from hexo_motion.core.promp import ProMP

JOINTS = ["left_hip", "left_knee", "right_hip", "right_knee"]


def training_model_file(folder, seconds: float = 20.0, dt: float = 0.002) -> pathlib.Path:
    """Fit the model and save it as ``folder/model.json``; returns the path. (`seconds` and `dt`
    of each wearer's walk: the slow test VM uses a shorter, coarser one.)"""
    from hexo_sim_node.subjects import get_subject
    from hexo_sim_node.wearer import VirtualWearer
    demos = []
    for seed, name in enumerate(("train_1", "train_2", "train_3")):
        wearer = VirtualWearer(get_subject(name), seed=seed)
        t = np.arange(0.0, seconds, dt)
        states = [wearer.state(x) for x in t]
        pos = np.array([s.position for s in states])
        hs_l = np.flatnonzero(np.diff(np.array([s.stride_index[0] for s in states])) > 0) + 1
        hs_r = np.flatnonzero(np.diff(np.array([s.stride_index[1] for s in states])) > 0) + 1
        for a, b in zip(hs_l[:-1], hs_l[1:]):
            right = [(c, d) for c, d in zip(hs_r[:-1], hs_r[1:]) if a <= c < b]
            if not right:
                continue
            c, d = right[0]
            zl = np.arange(100) / 100
            left = np.column_stack([np.interp(zl * (b - a) + a, np.arange(len(t)), pos[:, j]) for j in (0, 1)])
            rightq = np.column_stack([np.interp(zl * (d - c) + c, np.arange(len(t)), pos[:, j]) for j in (2, 3)])
            demos.append(np.column_stack([left, rightq]))
    path = pathlib.Path(folder) / "model.json"
    promp_io.save(ProMP.fit(demos, JOINTS), path)
    return path
