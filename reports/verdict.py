"""The verdict at the top of a trial report: OK / check / redo, each reason with what to do about it.

A technician reads this first. Every finding names what was seen (with the numbers and frames) and the
next step; "note" findings are worth knowing but do not lower the verdict.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

# Residual p95 over visible, non-outlier samples: a good optical fit is a few mm; the fitter flags single
# samples over 40 mm (FitConfig.outlier_mm) as outliers, so a p95 that high means whole frames are off.
P95_CHECK_MM = 20.0
P95_REDO_MM = 40.0
# Stage 1 lets a marker slide on the skin with a 1 cm penalty scale; 3 cm means placement or label is off.
DRIFT_CHECK_MM = 30.0
# Frames without a fit inside the motion (not at the ends): any is a hole; this share of the trial is a redo.
HOLES_REDO_SHARE = 0.10
ENDS_CHECK_SHARE = 0.25  # unfitted frames at the start / end (a diver under water) beyond this share
LAYOUT_REDO_SHARE = 0.5  # the trial lacks this share of the layout's markers: most likely the wrong layout

LEVELS = ("OK", "check", "redo")


@dataclass(frozen=True)
class Finding:
    level: str  # "note" | "check" | "redo"
    what: str   # what was seen, with numbers
    todo: str   # what to do about it


@dataclass(frozen=True)
class Verdict:
    level: str                     # "OK" | "check" | "redo"
    findings: tuple[Finding, ...]  # worst first

    @property
    def headline(self) -> str:
        n = sum(f.level != "note" for f in self.findings)
        return {"OK": "OK: the fit can be used as it is",
                "check": f"check: {n} thing{'s' if n != 1 else ''} to look at before using this fit",
                "redo": "redo: fix the data and fit again"}[self.level]


def frame_ranges(frames: Sequence[int] | np.ndarray, limit: int = 6) -> str:
    """'510-594, 700, 702-710 (+3 more)' for sorted frame indices."""
    f = np.asarray(frames, dtype=int)
    if len(f) == 0:
        return "-"
    breaks = np.flatnonzero(np.diff(f) > 1)
    starts = np.r_[f[0], f[breaks + 1]]
    ends = np.r_[f[breaks], f[-1]]
    parts = [f"{a}" if a == b else f"{a}-{b}" for a, b in zip(starts, ends)]
    more = f" (+{len(parts) - limit} more)" if len(parts) > limit else ""
    return ", ".join(parts[:limit]) + more


def _names(labels: Sequence[str], limit: int = 8) -> str:
    labels = list(labels)
    return ", ".join(labels[:limit]) + (f" (+{len(labels) - limit} more)" if len(labels) > limit else "")


def judge_fit(fit, present: np.ndarray, seen: np.ndarray) -> Verdict:
    """The verdict of one fit. present: (M,) the trial has a marker of that layout label; seen: (M,) it has at
    least one sample of it."""
    T = fit.num_frames
    valid = np.asarray(fit.frame_valid, dtype=bool)
    res = np.where(valid[:, None], fit.marker_residual_mm, np.nan)
    good = np.isfinite(res) & ~fit.outlier
    out: list[Finding] = []

    if not valid.any():
        return Verdict("redo", (Finding("redo", "no frame could be fitted (fewer than 3 usable markers in every "
                                                "frame, or none of the layout's markers in the trial)",
                                        "check that the trial is labelled and that --layout names its marker set, "
                                        "then ingest and fit again"),))

    labels = np.asarray(fit.marker_labels)
    absent = labels[~present]
    if len(absent) >= LAYOUT_REDO_SHARE * len(labels):
        out.append(Finding("redo", f"the trial has only {int(present.sum())} of the {len(labels)} markers of layout "
                                   f"{fit.layout_name} (missing: {_names(absent)})",
                           "fit again with the layout of this marker set (--layout cmu-41, plug-in-gait-39 or a "
                           "layout JSON)"))
    elif len(absent):
        out.append(Finding("note", f"{len(absent)} marker(s) of layout {fit.layout_name} are not in this trial: "
                                   f"{_names(absent)}; the fit uses the others",
                           "nothing, if the athlete wore a reduced set; if they are there under other names, "
                           "rename them in the capture software or use a layout with those names"))

    p95 = float(np.percentile(res[good], 95)) if good.any() else float("nan")
    if p95 > P95_CHECK_MM:
        per_frame = np.where(good, res, 0.0).sum(1) / np.maximum(good.sum(1), 1)
        bad = np.flatnonzero(valid & (per_frame > P95_CHECK_MM))
        out.append(Finding("redo" if p95 > P95_REDO_MM else "check",
                           f"residual p95 {p95:.1f} mm (over {P95_CHECK_MM:.0f} mm); frames with a mean residual "
                           f"over {P95_CHECK_MM:.0f} mm: {frame_ranges(bad)}",
                           "look at the 'worst residual' frame on the contact sheet and at the heatmap: one marker "
                           "off in all frames is its placement or label; all markers off in some frames is a lost "
                           "track (fast motion, many gaps): fill the gaps in the capture software and fit again; "
                           "a body the wrong size needs a static trial of this athlete in the session"))

    idx = np.flatnonzero(valid)
    inside = np.zeros(T, bool)
    inside[idx[0]:idx[-1] + 1] = True
    holes = np.flatnonzero(inside & ~valid)
    ends = np.flatnonzero(~inside)
    if len(holes):
        out.append(Finding("redo" if len(holes) > HOLES_REDO_SHARE * T else "check",
                           f"{len(holes)} frame(s) in the middle of the trial have no fit (fewer than 3 usable "
                           f"markers): frames {frame_ranges(holes)}",
                           "gap-fill or relabel those frames in the capture software (Nexus, QTM, Motive), export "
                           "the C3D again, ingest and fit"))
    if len(ends):
        out.append(Finding("check" if len(ends) > ENDS_CHECK_SHARE * T else "note",
                           f"{len(ends)} frame(s) at the start or end have no fit (fewer than 3 usable markers, "
                           f"e.g. a diver under water): frames {frame_ranges(ends)}",
                           "nothing if the motion is outside those frames; otherwise trim or gap-fill the trial"))

    never = labels[present & ~seen]
    if len(never):
        out.append(Finding("check", f"marker(s) labelled in the trial but never seen in any frame: {_names(never)}",
                           "the marker fell off, was hidden all trial or its label went to another marker: check "
                           "the labelling in the capture software (and the marker on the athlete before the next "
                           "trial)"))

    vis = np.isfinite(res).sum(0)
    rate = np.where(vis > 0, fit.outlier.sum(0) / np.maximum(vis, 1), 0.0)
    for m in np.flatnonzero(rate > 0.05):
        out.append(Finding("check", f"{labels[m]} is flagged as a swap / ghost / bad sample in {rate[m]:.1%} of the "
                                    f"frames it is seen: frames {frame_ranges(np.flatnonzero(fit.outlier[:, m]))}",
                           "look at those frames in the capture software: a swapped label (left / right, or two "
                           "markers on one segment) or a ghost marker; fix the labels, export, ingest and fit "
                           "again. The fit down-weights these samples, so a few are harmless"))

    drift = np.asarray(fit.marker_drift_mm, dtype=float)
    far = np.flatnonzero(drift > DRIFT_CHECK_MM)
    if len(far):
        far = far[np.argsort(-drift[far])]
        out.append(Finding("check", "stage 1 slid marker(s) far from where the layout puts them: "
                                    + ", ".join(f"{labels[m]} {drift[m]:.0f} mm" for m in far[:8])
                                    + (f" (+{len(far) - 8} more)" if len(far) > 8 else ""),
                           f"over {DRIFT_CHECK_MM:.0f} mm the marker was placed elsewhere on the athlete than the "
                           "layout expects, or its label belongs to another marker: check the placement photos "
                           "and the labels; if the placement is the lab's own, make a layout for it"))

    order = {"redo": 0, "check": 1, "note": 2}
    out.sort(key=lambda f: order[f.level])
    level = "redo" if any(f.level == "redo" for f in out) else "check" if any(f.level == "check" for f in out) else "OK"
    return Verdict(level, tuple(out))
