"""The trial report: does the fitted body sit on the markers, where does it not, and what shape is it.

- contact sheet: the fitted mesh with observed markers (dots) and model markers (crosses) at several frames
  from two views;
- per-marker residual over time (heatmap) with gaps and flagged outliers marked;
- a short MP4 of the fit with the camera turning around the body as it moves;
- shape summary (height, betas) and the quality summary.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from body.arrays import SMPLArrays
from body.render import OffscreenRenderer, PointSet, View
from reports import figures
from reports.html import HtmlReport
from reports.video import write_mp4

OBSERVED = "#1f5fd6"   # blue dots: markers as captured
MODEL = "#d62728"      # red crosses: markers carried by the fitted body


@dataclass(frozen=True)
class TrialReport:
    html: Path
    images: tuple[Path, ...]
    video: Path | None


def _observed_for(fit, trial) -> np.ndarray:
    """(T, M, 3) observed markers in the fit's marker order; NaN where missing or absent from the trial."""
    out = np.full((trial.num_frames, len(fit.marker_labels), 3), np.nan)
    index = {lab: i for i, lab in enumerate(trial.labels)}
    for m, lab in enumerate(fit.marker_labels):
        k = index.get(lab)
        if k is not None:
            out[:, m] = np.where(trial.missing[:, k, None], np.nan, trial.markers[:, k])
    return out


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


def _facing(root_rotvec: np.ndarray) -> np.ndarray:
    """Unit forward direction (x, 0, z) of a body whose root has this rotation (+Z at zero pose)."""
    from scipy.spatial.transform import Rotation

    f = Rotation.from_rotvec(root_rotvec).apply([0.0, 0.0, 1.0])
    f[1] = 0.0
    n = np.linalg.norm(f)
    return f / n if n > 1e-6 else np.array([0.0, 0.0, 1.0])


def _pick_frames(valid: np.ndarray, n: int) -> np.ndarray:
    idx = np.flatnonzero(valid)
    if len(idx) == 0:
        return idx
    return idx[np.unique(np.linspace(0, len(idx) - 1, min(n, len(idx))).round().astype(int))]


def write_trial_report(fit, trial, model: SMPLArrays, out_dir: str | Path, *, n_frames: int = 6,
                       video_frames: int = 90, video_fps: float = 30.0, size=(240, 320),
                       progress: Callable[[int, int], None] | None = None) -> TrialReport:
    """Render the report of one fitted trial into `out_dir` (index.html, PNGs, MP4).

    progress(done, total) is called after each rendered image (contact sheet, then video frames).
    """
    tick = _counter(progress)
    from mocap_ingest.fit.export import fitted_markers

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    s = fit.summary or {}
    page = HtmlReport(f"Trial {fit.trial_id}" + (f" ({fit.subject})" if fit.subject else ""))
    page.table(["frames", "valid", "rate (Hz)", "residual median (mm)", "p95 (mm)", "frames > 20 mm", "flagged frames",
                "height (m)"],
               [[fit.num_frames, int(fit.frame_valid.sum()), fit.rate_hz, s.get("residual_median_mm", float("nan")),
                 s.get("residual_p95_mm", float("nan")), s.get("share_frames_over_20mm", float("nan")),
                 s.get("flagged_frames", 0), s.get("height_m", float("nan"))]])
    if s.get("flagged_markers"):
        page.paragraph("markers flagged as outliers in more than 5% of their samples: "
                       + ", ".join(s["flagged_markers"]), cls="warn")
    images: list[Path] = []
    observed = _observed_for(fit, trial)
    predicted = fitted_markers(fit, model)
    frames = _pick_frames(fit.frame_valid, n_frames)
    video = None
    if len(frames):
        verts = _mesh(model, fit, frames)
        fwd = _facing(fit.poses[frames[0], 0])
        side = np.array([fwd[2], 0.0, -fwd[0]])  # the body's left, seen from the side
        views = [("front", View(direction=(fwd[0], 0.15, fwd[2]), distance=4.5)),
                 ("side", View(direction=(side[0], 0.15, side[2]), distance=4.5))]
        imgs, caps = [], []
        vframes = _pick_frames(fit.frame_valid, video_frames) if video_frames > 0 else frames[:0]
        with OffscreenRenderer(model.faces, window_size=size) as r:
            for name, view in views:
                for i, t in enumerate(frames):
                    pts = [PointSet(observed[t], OBSERVED, 0.014), PointSet(predicted[t], MODEL, 0.02, "cross")]
                    focus = 0.5 * (verts[i].min(0) + verts[i].max(0))
                    imgs.append(r.render(verts[i], pts, view, focus))
                    tick(2 * len(frames) + len(vframes))
                    caps.append(f"{name}, frame {t} ({t / fit.rate_hz:.2f} s)")
            p = figures.contact_sheet(imgs, caps, cols=len(frames), path=out / "contact_sheet.png",
                                      title="fitted body; blue dots: observed markers, red crosses: model markers")
            images.append(p)
            page.heading("Fitted body and markers")
            page.image(p.name, "top row front view, bottom row side view")


            def gen():
                vverts = _mesh(model, fit, vframes)
                for i, t in enumerate(vframes):
                    a = 2 * np.pi * i / max(len(vframes), 1)
                    view = View(direction=(float(np.sin(a)), 0.25, float(np.cos(a))), distance=5.5)
                    pts = [PointSet(observed[t], OBSERVED, 0.014), PointSet(predicted[t], MODEL, 0.02, "cross")]
                    yield r.render(vverts[i], pts, view, focus=0.5 * (vverts[i].min(0) + vverts[i].max(0)))
                    tick(2 * len(frames) + len(vframes))

            if len(vframes):
                video = write_mp4(gen(), out / "fit_turntable.mp4", video_fps)
                page.heading("Fit over time (camera turning)")
                page.video(video.name, f"{len(vframes)} frames of the trial, every "
                                       f"{max(1, fit.num_frames // max(len(vframes), 1))}th")
    else:
        page.paragraph("no valid frame: nothing to render", cls="warn")

    p = figures.residual_heatmap(fit.marker_residual_mm, fit.marker_labels, fit.rate_hz, out / "residuals.png",
                                 outlier=fit.outlier, title="marker residual (mm); grey = gap, red x = flagged outlier")
    images.append(p)
    page.heading("Per-marker residual over time")
    page.image(p.name)
    per_marker = [[lab, float(np.nanmedian(fit.marker_residual_mm[:, m])) if np.isfinite(fit.marker_residual_mm[:, m]).any()
                   else float("nan"), float(np.isnan(fit.marker_residual_mm[:, m]).mean()), int(fit.outlier[:, m].sum()),
                   float(fit.marker_drift_mm[m])]
                  for m, lab in enumerate(fit.marker_labels)]
    page.table(["marker", "median residual (mm)", "share missing", "outlier samples", "stage-1 drift (mm)"], per_marker)

    page.heading("Shape")
    page.table(["height (m)", *[f"beta {i}" for i in range(len(fit.betas))]],
               [[s.get("height_m", float("nan")), *[float(b) for b in fit.betas]]])
    page.paragraph(f"body model {fit.body_model_id} ({fit.body_model_digest[:12]}), layout {fit.layout_name}", cls="muted")
    html = page.write(out / "index.html")
    return TrialReport(html=html, images=tuple(images), video=video)
