"""Reduce SMPL-H (52 joints) and SMPL-X (55 joints) skeletons to SMPL's 24 joints.

Kept: the 22 shared body joints (pelvis..right_wrist) and a rigid hand per side: `left_hand` /
`right_hand` sit where the file regresses `*_middle1` (the middle-finger knuckle, close to SMPL's hand
joint) and take the skinning weights of every finger joint of that side. Other joints (jaw, eyes) give
their weights to the nearest kept ancestor. The reduced model equals the source model with fingers and
face at zero pose: a joint with identity local rotation moves rigidly with its parent, so merging its
weights changes nothing. Pose blend shapes of joints 1..21 are kept as they are; the rigid hands get none.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from body.arrays import SMPL_JOINT_NAMES, SMPL_PARENTS, BodyModelFormatError

__all__ = ["SMPLH_JOINT_NAMES", "SMPLX_JOINT_NAMES", "Reduced", "reduce_to_smpl24"]

log = logging.getLogger(__name__)

_HAND = tuple(f"{finger}{k}" for finger in ("index", "middle", "pinky", "ring", "thumb") for k in (1, 2, 3))
SMPLH_JOINT_NAMES: tuple[str, ...] = (SMPL_JOINT_NAMES[:22] + tuple(f"left_{h}" for h in _HAND)
                                      + tuple(f"right_{h}" for h in _HAND))
SMPLX_JOINT_NAMES: tuple[str, ...] = (SMPL_JOINT_NAMES[:22] + ("jaw", "left_eye_smplhf", "right_eye_smplhf")
                                      + SMPLH_JOINT_NAMES[22:])


@dataclass(frozen=True)
class Reduced:
    """The 24-joint versions of the joint-indexed arrays and a note of what was dropped."""

    J_regressor: np.ndarray   # (24, V)
    weights: np.ndarray       # (V, 24)
    posedirs: np.ndarray | None
    dropped: tuple[str, ...]  # human-readable notes


def reduce_to_smpl24(J_regressor: np.ndarray, weights: np.ndarray, posedirs: np.ndarray | None,
                     parents: np.ndarray, names: tuple[str, ...], source: str) -> Reduced:
    """Reduce (J, V) / (V, J) / (V, 3, 9(J-1)) arrays of an SMPL-H or SMPL-X model with joint `names`."""
    J = len(names)
    if tuple(int(p) for p in parents[:22]) != SMPL_PARENTS[:22]:
        raise BodyModelFormatError("the first 22 joints do not follow SMPL's kinematic tree; cannot reduce "
                                   "this skeleton to SMPL's 24 joints", path=source)
    index = {n: i for i, n in enumerate(names)}
    target = np.empty(J, dtype=np.int64)
    for j in range(J):
        k = j
        while k >= 22:                                   # walk up to a body joint
            k = int(parents[k])
        if j >= 22 and k in (20, 21):                    # a finger joint: merge into its side's rigid hand
            k = 22 if k == 20 else 23
        target[j] = k
    merge = np.zeros((J, 24))
    merge[np.arange(J), target] = 1.0

    reg = np.concatenate([J_regressor[:22], J_regressor[[index["left_middle1"], index["right_middle1"]]]])
    dropped = [f"{J - 22} joints ({', '.join(names[22:25])}, ...) merged into the body joints and two rigid "
               "hands at *_middle1"]
    if posedirs is not None:
        reduced_pd = np.zeros((posedirs.shape[0], 3, 9 * 23))
        reduced_pd[..., : 9 * 21] = posedirs[..., : 9 * 21]   # joints 1..21: same columns in every layout
        dropped.append(f"pose blend shapes of the {J - 22} finger/face joints (hands get none)")
        posedirs = reduced_pd
    for note in dropped:
        log.info("%s: reduced to SMPL-24: %s", source, note)
    return Reduced(J_regressor=reg, weights=weights @ merge, posedirs=posedirs, dropped=tuple(dropped))
