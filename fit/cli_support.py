"""The library calls behind `sportscap fit show` and `sportscap fit export` (store lookups, formatting)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from fit.fit_io import read_fit

__all__ = ["fit_summary", "export_fit"]


def _fit_file(store_dir, fit_id: str) -> Path:
    from mocap_ingest.store import Store

    with Store.open(store_dir, create=False) as store:
        return store.fit_path(fit_id)


def fit_summary(store_dir, fit_id: str) -> dict[str, Any]:
    """The quality summary of a stored fit, with its identity (trial, model, layout, code version) first."""
    fit = read_fit(_fit_file(store_dir, fit_id))
    s = dict(fit.summary)
    head = {"fit_id": fit_id, "trial_id": fit.trial_id, "subject": fit.subject, "body_model": fit.body_model_id,
            "layout": fit.layout_name, "code_version": fit.code_version}
    for k in ("residual_mean_mm", "residual_median_mm", "residual_p95_mm", "share_frames_over_20mm", "height_m",
              "stage1_seconds", "stage2_frames_per_s"):
        if isinstance(s.get(k), float):
            s[k] = round(s[k], 4)
    if "betas" in s:
        s["betas"] = [round(b, 3) for b in s["betas"]]
    return {**head, **s}


def export_fit(store_dir, fit_id: str, fmt: str | None, out: str | Path, body_model: str = "default", *,
               pose_width: int = 156) -> Path:
    """Export a stored fit; the format is `fmt` or, when None, the one `out`'s suffix names (a mismatch is
    refused before anything is read). AMASS: gender from the session manifest; C3D: the trial's own labels."""
    from body.loaders import load_body_arrays
    from fit.export import export_amass, export_c3d, export_format, trial_marker_labels
    from mocap_ingest.store import Store

    fmt = export_format(fmt, out)
    with Store.open(store_dir, create=False) as store:
        rec = store.fit(fit_id)
        fit = read_fit(store.fit_path(fit_id))
        trial_rec = store.trial(rec.trial_id, rec.revision)
        trial = store.load_trial(rec.trial_id, rec.revision) if fmt == "c3d" else None
    model = load_body_arrays(body_model)
    if fmt == "amass":
        return export_amass(fit, model, out, gender=trial_rec.sex or "neutral", pose_width=pose_width)
    return export_c3d(fit, model, out, labels=trial_marker_labels(fit, trial))
