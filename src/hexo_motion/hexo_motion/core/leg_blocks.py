"""A leg's share of a ProMP: its joints and their blocks of the stacked weight vector.

ProMP weights are stacked joint by joint, `num_basis` per joint, in the model's joint order
(core.promp). Everything that adapts or generates one leg (the PI^BB adapter, the reference
generator's trust region, the offline evaluation) takes the leg's slice through this module.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from hexo_common.joints import LEGS, leg_of as joint_leg


def weight_indices(joints: Sequence[int] | np.ndarray, num_basis: int) -> np.ndarray:
    """Indices into the stacked weight vector of the blocks of `joints` (model joint indices),
    in that joint order: (len(joints) * num_basis,) int."""
    idx = np.asarray(joints, dtype=int).reshape(-1)
    return (idx[:, None] * int(num_basis) + np.arange(int(num_basis))).reshape(-1)


@dataclass(frozen=True)
class LegBlock:
    """One leg of a model: `joint_names` (model order), `joints` their model indices (J_leg,),
    `weights` the indices of their weights in the stacked vector (J_leg * N,)."""

    leg: str
    joint_names: tuple[str, ...]
    joints: np.ndarray
    weights: np.ndarray

    def full(self, model_weights: np.ndarray, leg_weights: np.ndarray) -> np.ndarray:
        """A copy of `model_weights` (J * N,) with this leg's blocks replaced by `leg_weights`
        (J_leg * N,). Raises ValueError for a wrong size."""
        leg_weights = np.asarray(leg_weights, dtype=float).reshape(-1)
        if leg_weights.size != self.weights.size:
            raise ValueError(f"{leg_weights.size} weights for leg {self.leg}, expected {self.weights.size}")
        out = np.array(model_weights, dtype=float).reshape(-1)
        out[self.weights] = leg_weights
        return out


def leg_blocks(joint_names: Sequence[str], num_basis: int,
               leg_of: Callable[[str], str] = joint_leg) -> dict[str, LegBlock]:
    """The legs of a model with joints `joint_names`, in hexo_common.joints.LEGS order; a leg
    without joints is left out. `leg_of` names a joint's leg (default: its name prefix; raises
    ValueError for a joint without one)."""
    names = list(joint_names)
    legs = [leg_of(j) for j in names]
    out = {}
    for leg in LEGS:
        idx = np.array([k for k, lg in enumerate(legs) if lg == leg], dtype=int)
        if idx.size:
            out[leg] = LegBlock(leg, tuple(names[k] for k in idx), idx, weight_indices(idx, num_basis))
    unknown = sorted(set(legs) - set(LEGS))
    if unknown:
        raise ValueError(f"joints assigned to unknown legs {unknown} (legs are {list(LEGS)})")
    return out
