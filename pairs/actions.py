"""What the CLI calls for the paired dataset: a capture session's frames paired with a fit from the lab store."""
from __future__ import annotations

from pathlib import Path

from pairs.export import ExportResult

__all__ = ["export_from_store"]


def export_from_store(session: str | Path, out: str | Path, *, fit_id: str | None = None,
                      trial_id: str | None = None, camera: str | Path | None = None, labels: str | Path | None = None,
                      store: str | Path | None = None, body_model: str | Path = "default",
                      crop_size: int | None = None, every: int | None = None, first_pulse: int | None = None,
                      overwrite: bool = False) -> ExportResult:
    """Export SESSION's video frames with a fit from the store as OUT/pairs.h5.

    The fit: `fit_id`, or the latest fit of `trial_id` (exactly one of them). Sub-motion labels: the user's
    `labels` file (start,end,label in fit frames, end inclusive) if given, else the trial's annotation as
    parsed at ingest, else none. camera: default SESSION/camera.json. `None` options take `export_pairs`'s
    defaults.
    """
    from body import load_body_model
    from core.errors import NotFoundError, UserInputError
    from fit.fit_io import read_fit
    from mocap_ingest.annotation import load_annotation
    from mocap_ingest.store import Store
    from pairs.export import FitArrays, export_session, submotion_labels

    if (fit_id is None) == (trial_id is None):
        raise UserInputError("give exactly one of --fit FIT_ID or --trial TRIAL_ID")
    with Store.open(store, create=False) as st:
        if fit_id is None:
            latest = st.latest_fits().get(trial_id)
            if latest is None:
                raise NotFoundError(f"trial {trial_id!r} has no fit in the store", hint="run `sportscap fit` first")
            fit_id = latest.fit_id
        f = read_fit(st.fit_path(fit_id))
        ann = load_annotation(labels) if labels is not None else st.trial(f.trial_id).annotation
    arrays = FitArrays(f.betas, f.poses, f.trans, f.rate_hz, f.frame_valid, source=fit_id)
    sub, names = None, ()
    if ann is not None:
        sub, names = submotion_labels(f.num_frames, ann.spans(f.num_frames))
    given = {k: v for k, v in (("crop_size", crop_size), ("every", every), ("first_pulse", first_pulse))
             if v is not None}
    return export_session(session, camera if camera is not None else Path(session) / "camera.json", arrays,
                          load_body_model(body_model), out, submotion=sub, submotions=names, overwrite=overwrite,
                          **given)
