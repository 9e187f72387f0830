"""The trial report: can this fit be used, and if not, what to do; where the body does not sit on the markers.

- the verdict (OK / check / redo) with each reason and what to do about it (reports.verdict);
- contact sheet: the fitted mesh with observed markers (dots) and model markers (crosses) at the frames that
  matter (worst residual, fastest rotation, head lowest, events; reports.keyframes), seen from the body's own
  front and left side;
- a short WebM (VP8, plays in browsers) of the fit with the camera turning around the body as it moves;
- per-marker residual over time (heatmap, with gaps, flagged outliers and events) and per-marker table;
- shape summary (height, betas).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from body.arrays import SMPLArrays
from body.render import OffscreenRenderer, PointSet, View
from core.text import ordinal
from core.video import write_webm
from reports import figures
from reports.html import HtmlReport
from reports.keyframes import KeyFrame, body_track, event_name, pick_key_frames
from reports.verdict import Verdict, judge_fit

OBSERVED = "#1f5fd6"   # blue dots: markers as captured
MODEL = "#d62728"      # red crosses: markers carried by the fitted body
EXTRA = "#999999"      # grey dots: trial markers the layout does not have (not fitted)
VIDEO_NAME = "fit_turntable.webm"


@dataclass(frozen=True)
class TrialReport:
    html: Path
    images: tuple[Path, ...]
    video: Path | None
    verdict: Verdict
    key_frames: tuple[KeyFrame, ...] = ()  # the contact sheet's frames and why each was picked


def _observed_for(fit, trial) -> tuple[np.ndarray, np.ndarray]:
    """(T, M, 3) observed markers in the fit's marker order (NaN where missing or absent from the trial), and
    (M,) whether the trial has that label at all."""
    out = np.full((trial.num_frames, len(fit.marker_labels), 3), np.nan)
    present = np.zeros(len(fit.marker_labels), bool)
    index = {lab: i for i, lab in enumerate(trial.labels)}
    for m, lab in enumerate(fit.marker_labels):
        k = index.get(lab)
        if k is not None:
            present[m] = True
            out[:, m] = np.where(trial.missing[:, k, None], np.nan, trial.markers[:, k])
    return out, present


def _extra_markers(fit, trial) -> tuple[list[str], np.ndarray]:
    """Trial labels the layout does not have, and their (T, E, 3) positions (NaN where missing)."""
    layout = set(fit.marker_labels)
    cols = [k for k, lab in enumerate(trial.labels) if lab not in layout]
    if not cols:
        return [], np.zeros((trial.num_frames, 0, 3))
    xyz = np.where(trial.missing[:, cols, None], np.nan, trial.markers[:, cols])
    return [trial.labels[k] for k in cols], xyz


def _mesh(model: SMPLArrays, fit, frames: np.ndarray) -> np.ndarray:
    """(len(frames), V, 3) fitted vertices of the given (valid) frames."""
    import torch

    from body.model import BodyModel

    bm = BodyModel(model, dtype=torch.float32)
    n = len(frames)
    betas = torch.as_tensor(np.repeat(fit.betas[None], n, 0), dtype=torch.float32)
    with torch.no_grad():
        out = bm(torch.as_tensor(fit.poses[frames], dtype=torch.float32), betas,
                 torch.as_tensor(fit.trans[frames], dtype=torch.float32))
    return out.vertices.numpy()


def _counter(progress: Callable[[int, int], None] | None) -> Callable[[int], None]:
    done = [0]

    def tick(total: int) -> None:
        done[0] += 1
        if progress is not None:
            progress(done[0], total)

    return tick


def _even_frames(valid: np.ndarray, n: int) -> np.ndarray:
    idx = np.flatnonzero(valid)
    if len(idx) == 0 or n <= 0:
        return idx[:0]
    return idx[np.unique(np.linspace(0, len(idx) - 1, min(n, len(idx))).round().astype(int))]


def _view(verts: np.ndarray, direction, elevation: float, aspect: float,
          margin: float = 1.12) -> tuple[View, np.ndarray]:
    """A camera from `direction` (horizontal, raised by `elevation`) far enough that the whole mesh fits an image
    of width/height `aspect` (VTK's 30 deg vertical view angle), and the point it looks at."""
    d = np.array([direction[0], elevation, direction[2]], dtype=float)
    d /= np.linalg.norm(d)
    right = np.cross([0.0, 1.0, 0.0], d)
    right /= np.linalg.norm(right)
    up = np.cross(d, right)
    lo, hi = verts.min(0), verts.max(0)
    c = 0.5 * (lo + hi)
    rel = verts - c
    half_w, half_h, depth = np.abs(rel @ right).max(), np.abs(rel @ up).max(), np.abs(rel @ d).max()
    t = np.tan(np.radians(15.0))
    dist = margin * max(half_h / t, half_w / (t * aspect)) + depth
    return View(direction=tuple(d), distance=float(max(dist, 1.0))), c


def _radius(v: np.ndarray) -> float:
    """Radius of the sphere around the mesh's bounding-box centre that holds all of it."""
    return float(np.linalg.norm(v - 0.5 * (v.min(0) + v.max(0)), axis=1).max())


def _num(summary: dict, key: str) -> float:
    """A summary figure, NaN (shown as '-') where the fit has none."""
    v = summary.get(key)
    return float("nan") if v is None else float(v)


def _pct(x: float) -> str:
    return "-" if x != x else f"{100 * x:.1f}"


def write_trial_report(fit, trial, model: SMPLArrays, out_dir: str | Path, *, n_frames: int = 6,
                       video_frames: int = 90, video_fps: float = 30.0, size=(190, 260), video_size=(240, 320),
                       renderer: OffscreenRenderer | None = None,
                       progress: Callable[[int, int], None] | None = None) -> TrialReport:
    """Render the report of one fitted trial into `out_dir` (index.html, PNGs, WebM).

    size / video_size: (width, height) of each contact-sheet image / of the video. renderer: an
    OffscreenRenderer of `model`'s faces to reuse (several reports, one VTK scene); it is resized and left
    open. progress(done, total) is called after each rendered image.
    """
    tick = _counter(progress)
    from fit.export import fitted_markers

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("fit_turntable.mp4",):  # reports written before the WebM switch
        (out / stale).unlink(missing_ok=True)
    s = fit.summary or {}
    observed, present = _observed_for(fit, trial)
    seen = np.isfinite(observed).all(axis=2).any(axis=0)
    verdict = judge_fit(fit, present, seen)
    extra_labels, extra_xyz = _extra_markers(fit, trial)

    page = HtmlReport(f"Trial {fit.trial_id}" + (f" ({fit.subject})" if fit.subject else ""))
    page.verdict(verdict.level, verdict.headline, [(f.level, f.what, f.todo) for f in verdict.findings])
    page.table(["frames", "fitted frames", "rate (Hz)", "residual median (mm)", "residual p95 (mm)",
                "fitted frames with mean residual > 20 mm (%)", "frames with a flagged marker", "height (m)"],
               [[fit.num_frames, int(fit.frame_valid.sum()), fit.rate_hz, _num(s, "residual_median_mm"),
                 _num(s, "residual_p95_mm"), _pct(_num(s, "share_frames_over_20mm")), s.get("flagged_frames", 0),
                 _num(s, "height_m")]])
    images: list[Path] = []
    predicted = fitted_markers(fit, model)
    track = body_track(fit, model)
    keys = pick_key_frames(fit, track, n_frames, model.joint_names)
    frames = np.array([k.frame for k in keys], dtype=int)
    vframes = _even_frames(fit.frame_valid, video_frames)
    video = None
    own = renderer is None
    if len(frames):
        todo = 2 * len(frames) + len(vframes)
        allf = np.unique(np.r_[frames, vframes])
        verts_all = _mesh(model, fit, allf)  # one body-model pass for the sheet and the video
        row = {int(t): i for i, t in enumerate(allf)}
        r = OffscreenRenderer(model.faces, window_size=size) if own else renderer
        r.resize(*size)
        try:
            def points(t: int) -> list[PointSet]:
                return [PointSet(observed[t], OBSERVED, 0.014), PointSet(predicted[t], MODEL, 0.02, "cross"),
                        PointSet(extra_xyz[t], EXTRA, 0.01)]

            imgs, caps = [], []
            for view_name in ("front", "left side"):
                for k in keys:
                    t = k.frame
                    v = verts_all[row[t]]
                    f = track.front[t]
                    d = f if view_name == "front" else np.array([f[2], 0.0, -f[0]])  # the body's left
                    view, focus = _view(v, d, 0.15, size[0] / size[1])
                    imgs.append(r.render(v, points(t), view, focus))
                    tick(todo)
                    caps.append("\n".join([f"{view_name}, frame {t} ({t / fit.rate_hz:.2f} s)", *k.reasons]))
            p = figures.contact_sheet(
                imgs, caps, cols=len(keys), path=out / "contact_sheet.png",
                title="fitted body at the frames that matter;",
                legend=[("blue dots: observed markers", OBSERVED), ("red crosses: model markers", MODEL)]
                + ([("grey dots: not in the layout", EXTRA)] if extra_labels else []))
            images.append(p)
            page.heading("Fitted body and markers")
            page.image(p.name, "top row: from the body's front (the way the pelvis faces); bottom row: from its "
                               "left side. Frames picked for the worst residual, fastest rotation, head lowest, "
                               "events (the reason under each), then spread over the rest of the trial")

            # one distance for the whole clip, from the largest bounding sphere: the body neither pumps in and
            # out nor leaves the picture as the camera turns
            r.resize(*video_size)
            half = min(np.radians(15.0), np.arctan(np.tan(np.radians(15.0)) * video_size[0] / video_size[1]))
            radius = max((_radius(verts_all[row[int(t)]]) for t in vframes), default=1.0)
            dist = 0.9 * radius / np.sin(half)  # a sphere is loose around a body: 0.9 still shows all of it

            def gen():
                a0 = float(np.arctan2(track.front[vframes[0], 0], track.front[vframes[0], 2]))
                for i, t in enumerate(vframes):
                    a = a0 + 2 * np.pi * i / max(len(vframes), 1)
                    v = verts_all[row[int(t)]]
                    view = View(direction=(float(np.sin(a)), 0.25, float(np.cos(a))), distance=dist)
                    yield r.render(v, points(int(t)), view, focus=0.5 * (v.min(0) + v.max(0)))
                    tick(todo)

            if len(vframes):
                video = write_webm(gen(), out / VIDEO_NAME, video_fps)
                step = max(1, fit.num_frames // max(len(vframes), 1))
                page.heading("Fit over time (camera turning)")
                page.video(video.name, f"{len(vframes)} frames of the trial"
                                       + (f", every {ordinal(step)} frame" if step > 1 else "")
                                       + f", played at {video_fps:.0f} frames/s")
        finally:
            if own:
                r.close()
    else:
        page.paragraph("no fitted frame: nothing to render", cls="warn")

    # Rows only for markers the trial has: a layout marker absent from the trial is not "100 % missing"
    rows = np.flatnonzero(present)
    if len(rows):
        events = [(int(e.frame), event_name(e)) for e in (fit.events or ()) if 0 <= int(e.frame) < fit.num_frames]
        p = figures.residual_heatmap(fit.marker_residual_mm[:, rows], [fit.marker_labels[m] for m in rows], fit.rate_hz,
                                     out / "residuals.png", outlier=fit.outlier[:, rows], events=events,
                                     frame_valid=fit.frame_valid,
                                     title="marker residual (mm); light grey = marker missing, dark grey = frame "
                                           "not fitted, red x = flagged outlier, dashed = event")
        images.append(p)
        page.heading("Per-marker residual over time")
        page.image(p.name)
        res = fit.marker_residual_mm
        per_marker = [[fit.marker_labels[m],
                       float(np.nanmedian(res[:, m])) if np.isfinite(res[:, m]).any() else float("nan"),
                       _pct(float(np.isnan(observed[:, m]).any(axis=1).mean())), int(fit.outlier[:, m].sum()),
                       float(fit.marker_drift_mm[m])] for m in rows]
        page.table(["marker", "median residual (mm)", "missing (% of frames)",
                    "frames flagged (swap / ghost / bad sample)",
                    "stage-1 slide from layout vertex (mm)"], per_marker)
    absent = [fit.marker_labels[m] for m in np.flatnonzero(~present)]
    if absent:
        page.paragraph(f"not in this trial (layout {fit.layout_name} has them; not fitted, not shown): "
                       + ", ".join(absent), cls="muted")
    if extra_labels:
        page.paragraph(f"in the trial but not in layout {fit.layout_name} (not fitted; grey dots on the sheet): "
                       + ", ".join(extra_labels), cls="muted")

    page.heading("Shape")
    page.table(["height (m)", *[f"beta {i} (unitless)" for i in range(len(fit.betas))]],
               [[_num(s, "height_m"), *[float(b) for b in fit.betas]]])
    page.paragraph(f"body model {fit.body_model_id} ({fit.body_model_digest[:12]}), layout {fit.layout_name}",
                   cls="muted")
    html = page.write(out / "index.html")
    return TrialReport(html=html, images=tuple(images), video=video, verdict=verdict, key_frames=tuple(keys))
