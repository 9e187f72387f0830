"""One body per calibration: before stage 1 pools trials, check from the markers that they are one person.

A marker pair on one rigid segment (knee-ankle on the shank, the two ASIS on the pelvis, the head markers)
keeps its distance whatever the pose, and that distance scales with the person. `rigid_distances` takes
each pair's median distance in a trial; two trials are one body when the pairs they share agree within
`TOLERANCE` (median relative difference over the pairs, so one re-stuck marker does not split a person).
`group_bodies` splits a candidate group (one subject of one session) into bodies.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

__all__ = ["RIGID_PAIRS", "TOLERANCE", "BodyGroups", "body_mismatch", "group_bodies", "rigid_distances"]

# Canonical label pairs on one rigid segment (head, pelvis, shank, foot, upper arm, forearm, wrist bar, thorax).
RIGID_PAIRS: tuple[tuple[str, str], ...] = (
    ("LFHD", "RFHD"), ("LBHD", "RBHD"), ("LFHD", "LBHD"), ("RFHD", "RBHD"),
    ("LASI", "RASI"), ("LPSI", "RPSI"), ("LASI", "LPSI"), ("RASI", "RPSI"),
    ("LKNE", "LANK"), ("RKNE", "RANK"), ("LANK", "LHEE"), ("RANK", "RHEE"), ("LHEE", "LTOE"), ("RHEE", "RTOE"),
    ("LSHO", "LELB"), ("RSHO", "RELB"), ("LELB", "LWRA"), ("RELB", "RWRA"), ("LWRA", "LWRB"), ("RWRA", "RWRB"),
    ("C7", "CLAV"), ("CLAV", "STRN"),
)
# Median over the shared pairs of the relative difference. Measured (`python bench/session_frame.py`): one
# simulated athlete's trials agree within 0.8 %, a real static vs movement trial of one person (pycgm) to
# 1.9 %; different simulated athletes differ by 2.8 % and more (median 5-6 %), people of clearly different
# heights by 10 % and more. Two similar people may be pooled; one person is not split.
TOLERANCE = 0.03
MIN_PAIRS = 3        # fewer shared pairs: the check cannot be made
MIN_FRAMES = 10      # frames where both markers of a pair are seen


def rigid_distances(markers: np.ndarray, labels: Sequence[str], missing: np.ndarray | None = None) -> dict[str, float]:
    """Median distance (m) of every rigid pair the trial has: markers (T, K, 3), NaN where missing.

    Keys are "A-B". Pairs seen together in fewer than MIN_FRAMES frames are left out.
    """
    col = {l: i for i, l in enumerate(labels)}
    pts = np.asarray(markers, dtype=np.float64)
    if missing is not None:
        pts = np.where(np.asarray(missing, bool)[..., None], np.nan, pts)
    out: dict[str, float] = {}
    for a, b in RIGID_PAIRS:
        if a in col and b in col:
            d = np.linalg.norm(pts[:, col[a]] - pts[:, col[b]], axis=1)
            d = d[np.isfinite(d)]
            if d.size >= MIN_FRAMES:
                out[f"{a}-{b}"] = float(np.median(d))
    return out


def body_mismatch(a: Mapping[str, float], b: Mapping[str, float]) -> tuple[float | None, int]:
    """(median relative difference over the shared pairs, number of shared pairs); None when too few."""
    common = sorted(set(a) & set(b))
    if len(common) < MIN_PAIRS:
        return None, len(common)
    rel = [abs(a[k] - b[k]) / max(0.5 * (a[k] + b[k]), 1e-9) for k in common]
    return float(np.median(rel)), len(common)


@dataclass(frozen=True)
class BodyGroups:
    """Indices of the trials of each body (in the order given), and one line per decision worth saying."""

    groups: tuple[tuple[int, ...], ...]
    notes: tuple[str, ...]


def group_bodies(names: Sequence[str], distances: Sequence[Mapping[str, float]], *, identified: bool) -> BodyGroups:
    """Split trials into bodies: a trial joins the first body whose pair distances (median of its trials)
    agree within TOLERANCE, else it starts a body of its own.

    identified: the trials share a subject identity (label prefix, SUBJECTS, manifest, file name); then a
    trial the check cannot judge (too few shared pairs) stays with them. Unidentified trials are never
    pooled without the check.
    """
    groups: list[list[int]] = []
    refs: list[dict[str, float]] = []
    notes: list[str] = []
    for i, d in enumerate(distances):
        placed = False
        for g, ref in enumerate(refs):
            mis, n = body_mismatch(d, ref)
            if (mis is not None and mis <= TOLERANCE) or (mis is None and identified):
                groups[g].append(i)
                keys = set().union(*(distances[j].keys() for j in groups[g]))
                refs[g] = {k: float(np.median([distances[j][k] for j in groups[g] if k in distances[j]]))
                           for k in keys}
                if mis is None:
                    notes.append(f"{names[i]}: only {n} rigid marker pairs shared with {names[groups[g][0]]}, "
                                 "pooled by its subject id without the body check")
                placed = True
                break
        if not placed:
            if groups:
                best = [body_mismatch(d, r) for r in refs]
                said = ", ".join(f"{names[groups[g][0]]}: {'-' if m is None else f'{100 * m:.0f}%'}"
                                 for g, (m, _) in enumerate(best))
                notes.append(f"{names[i]} is another body (rigid marker distances differ: {said}; "
                             f"tolerance {100 * TOLERANCE:.0f}%)")
            groups.append([i])
            refs.append(dict(d))
    return BodyGroups(tuple(tuple(g) for g in groups), tuple(notes))
