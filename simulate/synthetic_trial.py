"""Synthetic marker trials with ground truth for the fitter's tests and benchmarks: one body, sinusoid motion
(`simulate_session` is the full lab simulator; this is the small, fast one the fit tests need).

Smooth motion: each joint angle is a sum of two sinusoids (amplitudes per joint group), the root turns
and walks; markers sit on random or given vertices at the skin distance along the posed normal, posed by
`body.lbs` (the torch model, float64), not by the fitter's own rig, so that the tests' oracle is not the code
under test; noise, gaps, label swaps and ghosts are optional. Everything is deterministic for a seed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from body.arrays import SMPLArrays
from body.kinematics import BodyShape
from body.markers.layouts import DEFAULT_OFFSET_M
from mocap_ingest.trial import Trial

__all__ = ["SyntheticTrial", "make_synthetic_trial", "synthetic_poses", "plausible_layout"]

# Angle amplitude (rad) per SMPL joint for the synthetic motion.
_AMP = np.array([0.0, 0.6, 0.6, 0.15, 0.8, 0.8, 0.1, 0.3, 0.3, 0.1, 0.1, 0.1,
                 0.15, 0.1, 0.1, 0.2, 0.6, 0.6, 0.8, 0.8, 0.3, 0.3, 0.1, 0.1])


# Markers per SMPL joint (on the vertices it dominates) for a plausible 41-marker full-body set.
_PER_JOINT = (4, 2, 2, 1, 2, 2, 1, 2, 2, 2, 1, 1, 1, 1, 1, 3, 2, 2, 2, 2, 2, 2, 1, 1)


def plausible_layout(model: SMPLArrays, seed: int = 0) -> np.ndarray:
    """(M,) vertex ids spread like a real marker set: a few per body segment, far apart within it."""
    rng = np.random.default_rng(seed)
    W = np.asarray(model.weights)
    owner = np.argmax(W, axis=1)
    dom = W.max(axis=1)
    ids = []
    for j, count in enumerate(_PER_JOINT[: model.num_joints]):
        cand = np.flatnonzero((owner == j) & (dom > 0.6))
        if len(cand) == 0:
            continue
        pick = [int(rng.choice(cand))]
        for _ in range(min(count, len(cand)) - 1):  # farthest-point sampling within the segment
            d = np.min(np.linalg.norm(model.v_template[cand][:, None] - model.v_template[pick][None], axis=2), axis=1)
            pick.append(int(cand[np.argmax(d)]))
        ids.extend(pick)
    return np.array(ids)


@dataclass(frozen=True, eq=False)
class SyntheticTrial:
    trial: Trial
    betas: np.ndarray          # (S,)
    poses: np.ndarray          # (T, J, 3) rad
    trans: np.ndarray          # (T, 3) m
    vertex_ids: np.ndarray     # (M,) layout vertices
    points: np.ndarray         # (M, 3) rest marker positions (m): rest vertex + skin distance along the rest normal
    swaps: tuple[tuple[int, int, int, int], ...]  # (frame_start, frame_end, marker_a, marker_b)


def synthetic_poses(T: int, rate_hz: float, rng: np.random.Generator, speed: float = 1.0):
    """(T, 24, 3) poses and (T, 3) trans of smooth random motion."""
    t = np.arange(T) / rate_hz
    f = rng.uniform(0.3, 1.2, size=(2, 24, 3)) * speed
    ph = rng.uniform(0, 2 * np.pi, size=(2, 24, 3))
    a = _AMP[None, :, None] * rng.uniform(0.3, 1.0, size=(2, 24, 3))
    poses = sum(a[i] * np.sin(2 * np.pi * f[i] * t[:, None, None] + ph[i]) for i in range(2))
    knee = np.abs(poses[:, 4:6, 0])
    poses[:, 4:6, 0] = knee                                  # knees bend one way
    poses[:, 18, 1] = -np.abs(poses[:, 18, 1])
    poses[:, 19, 1] = np.abs(poses[:, 19, 1])
    poses[:, 0] = np.stack([0.1 * np.sin(0.7 * t), 0.8 * t * speed, 0.05 * np.sin(1.1 * t)], axis=1)
    trans = np.stack([0.5 * np.sin(0.3 * t * speed), 0.02 * np.sin(2 * t), 0.4 * t * speed], axis=1)
    return poses, trans


def _lbs_markers(model: SMPLArrays, vertex_ids: np.ndarray, skin_m: float, poses: np.ndarray, betas: np.ndarray,
                 trans: np.ndarray) -> np.ndarray:
    """(T, M, 3) markers: posed vertices + skin_m * posed normals, from body.lbs in float64."""
    import torch

    from body.model import BodyModel

    with torch.no_grad():
        sub = BodyModel(model, dtype=torch.float64).subset(vertex_ids, with_normals=True)
        out = sub(torch.tensor(poses), torch.tensor(np.tile(betas, (len(poses), 1))), torch.tensor(trans))
    return (out.vertices + skin_m * out.normals).numpy()


def make_synthetic_trial(
    model: SMPLArrays,
    *,
    frames: int = 240,
    rate_hz: float = 120.0,
    vertex_ids: np.ndarray | None = None,
    labels: tuple[str, ...] | None = None,
    betas: np.ndarray | None = None,
    noise_m: float = 0.0,
    gap_fraction: float = 0.0,
    swap_fraction: float = 0.0,
    ghosts: int = 0,
    skin_m: float = DEFAULT_OFFSET_M,
    speed: float = 1.0,
    seed: int = 0,
) -> SyntheticTrial:
    """Markers of a synthetic motion on `model`. gap_fraction: share of samples removed in gaps of ~0.1-0.5 s;
    swap_fraction: share of frames in which a random marker pair swaps labels (in spans of ~10-30 frames)."""
    rng = np.random.default_rng(seed)
    shape = BodyShape.from_model(model)
    S = shape.num_betas
    betas = rng.normal(0, 0.7, size=S) if betas is None else np.asarray(betas, dtype=np.float64)
    if vertex_ids is None:
        vertex_ids = plausible_layout(model, seed)
    vertex_ids = np.asarray(vertex_ids)
    M = len(vertex_ids)
    labels = tuple(labels) if labels is not None else tuple(f"M{k:02d}" for k in range(M))
    normals = shape.vertex_normals(betas)
    points = shape.rest_vertices(betas, vertex_ids) + skin_m * normals[vertex_ids]
    poses, trans = synthetic_poses(frames, rate_hz, rng, speed)
    markers = _lbs_markers(model, vertex_ids, skin_m, poses, betas, trans)
    markers = markers + rng.normal(0, noise_m, size=markers.shape) if noise_m > 0 else markers
    missing = np.zeros((frames, M), dtype=bool)
    if gap_fraction > 0:
        target = gap_fraction * frames * M
        while missing.sum() < target:
            k = rng.integers(M)
            length = int(rng.uniform(0.1, 0.5) * rate_hz)
            s = rng.integers(0, max(1, frames - length))
            missing[s:s + length, k] = True
    swaps = []
    if swap_fraction > 0:
        n_swapped = 0
        while n_swapped < swap_fraction * frames:
            a, b = rng.choice(M, 2, replace=False)
            length = int(rng.integers(10, 31))
            s = int(rng.integers(0, max(1, frames - length)))
            markers[s:s + length, [a, b]] = markers[s:s + length, [b, a]]
            missing[s:s + length, [a, b]] = missing[s:s + length, [b, a]]
            swaps.append((s, s + length, int(a), int(b)))
            n_swapped += length
    markers[missing] = np.nan
    unl = np.full((frames, ghosts, 3), np.nan)
    for g in range(ghosts):
        s = rng.integers(0, frames)
        e = min(frames, s + rng.integers(5, 60))
        unl[s:e, g] = markers[s, rng.integers(M)] + rng.normal(0, 0.1, 3) if np.isfinite(markers[s]).any() else 0.0
    trial = Trial(
        source="<synthetic>", subject="Synth", rate_hz=rate_hz, first_frame=0, labels=labels, raw_labels=labels,
        markers=markers, missing=missing, residuals=np.where(missing, -1.0, 0.0), unlabeled=unl,
        unlabeled_labels=tuple(f"*{g}" for g in range(ghosts)),
    )
    return SyntheticTrial(trial, betas, poses, trans, vertex_ids, points, tuple(swaps))
