"""A leg's share of a ProMP: its joints and their blocks of the stacked weight vector.

ProMP weights are stacked joint by joint, `num_basis` per joint, in the model's joint order
(core.promp). Everything that adapts or generates one leg (the PI^BB adapter, the reference
generator's trust region, the offline evaluation) takes the leg's slice through this module.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from hexo_common.joints import leg_joints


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


def leg_blocks(joint_names: Sequence[str], num_basis: int) -> dict[str, LegBlock]:
    """The legs of a model with joints `joint_names` (a joint's leg is its name prefix), in
    hexo_common.joints.LEGS order; a leg without joints is left out. Raises ValueError for a
    joint without a leg prefix."""
    names = list(joint_names)
    return {leg: LegBlock(leg, tuple(names[k] for k in idx), np.array(idx, dtype=int), weight_indices(idx, num_basis))
            for leg, idx in leg_joints(names).items()}
