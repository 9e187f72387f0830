"""One function per `sportscap fit` command: what the CLI calls (parse there, work here, print there).

`sportscap fit TRIAL_OR_SESSION` (run) calls `fit.pipeline.fit_store`, which returns frozen `FitOutcome`s;
`show` and `export` are here.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from fit.fit_io import read_fit

__all__ = ["ExportedFit", "FitSummary", "export", "show"]

_ROUNDED = ("residual_mean_mm", "residual_median_mm", "residual_p95_mm", "share_frames_over_20mm", "height_m",
            "stage1_seconds", "stage2_frames_per_s")


@dataclass(frozen=True)
class FitSummary:
    """A stored fit's identity and its quality summary (figures rounded for people, betas to 3 places)."""

    fit_id: str
    trial_id: str
    subject: str | None
    body_model: str
    layout: str
    code_version: str
    quality: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        """What `fit show` prints: the identity first, then the summary (a summary key of the same name wins)."""
        head = {k: v for k, v in asdict(self).items() if k != "quality"}
        return {**head, **self.quality}


@dataclass(frozen=True)
class ExportedFit:
    """An exported fit as read back from the file it wrote (what another tool will see). c3d: markers;
    amass: pose_width, betas, gender, surface_model_type (the others None)."""

    fit_id: str
    format: str                 # amass | c3d
    path: Path
    frames: int
    rate_hz: float
    markers: int | None = None
    pose_width: int | None = None
    betas: int | None = None
    gender: str | None = None
    surface_model_type: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {k: str(v) if k == "path" else v for k, v in asdict(self).items() if v is not None}


def _fit_file(store_dir, fit_id: str) -> Path:
    from mocap_ingest.store import Store

    with Store.open(store_dir, create=False) as store:
        return store.fit_path(fit_id)


def show(fit_id: str, *, store: str | Path | None = None) -> FitSummary:
    """The quality summary of a stored fit, with its identity (trial, model, layout, code version)."""
    fit = read_fit(_fit_file(store, fit_id))
    s = dict(fit.summary)
    for k in _ROUNDED:
        if isinstance(s.get(k), float):
            s[k] = round(s[k], 4)
    if "betas" in s:
        s["betas"] = [round(b, 3) for b in s["betas"]]
    return FitSummary(fit_id, fit.trial_id, fit.subject, fit.body_model_id, fit.layout_name, fit.code_version, s)


def export(fit_id: str, out: str | Path, *, fmt: str | None = None, store: str | Path | None = None,
           body_model: str = "default", pose_width: int | None = None) -> ExportedFit:
    """Export a stored fit; the format is `fmt` or, when None, the one `out`'s suffix names (a mismatch is
    refused before anything is read). AMASS: gender from the session manifest, `pose_width` None is
    `export_amass`'s default; C3D: the trial's own labels. Returns the file's figures read back from it."""
    from body.loaders import load_body_arrays
    from core.options import given
    from fit.export import export_amass, export_c3d, export_format, trial_marker_labels
    from mocap_ingest.store import Store

    fmt = export_format(fmt, out)
    with Store.open(store, create=False) as st:
        rec = st.fit(fit_id)
        fit = read_fit(st.fit_path(fit_id))
        trial_rec = st.trial(rec.trial_id, rec.revision)
        trial = st.load_trial(rec.trial_id, rec.revision) if fmt == "c3d" else None
    model = load_body_arrays(body_model)
    if fmt == "amass":
        path = export_amass(fit, model, out, gender=trial_rec.sex or "neutral", **given(pose_width=pose_width))
    else:
        path = export_c3d(fit, model, out, labels=trial_marker_labels(fit, trial))
    return _read_back(fit_id, Path(path))


def _read_back(fit_id: str, path: Path) -> ExportedFit:
    if path.suffix.lower() == ".c3d":
        from mocap_ingest.c3d_read import read_trial

        t = read_trial(path)
        return ExportedFit(fit_id, "c3d", path, t.num_frames, float(t.rate_hz), markers=t.num_markers)
    import numpy as np

    with np.load(path, allow_pickle=False) as d:
        return ExportedFit(fit_id, "amass", path, int(d["poses"].shape[0]), float(d["mocap_framerate"]),
                           pose_width=int(d["poses"].shape[1]), betas=int(d["betas"].shape[-1]),
                           gender=str(d["gender"]), surface_model_type=str(d["surface_model_type"]))
