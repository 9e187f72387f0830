"""One function per `sportscap report` command: resolve what to report on, then render it."""
from __future__ import annotations

from pathlib import Path

from core.errors import NotFoundError
from reports.prior_report import PriorReport, write_prior_report
from reports.trial_report import TrialReport, write_trial_report


def report_json(rep: TrialReport | PriorReport) -> dict:
    """What `sportscap report ... --json` prints: the files written and, for a trial, the verdict and the
    contact sheet's frames with why each was picked."""
    out = {"html": str(rep.html), "images": [str(p) for p in rep.images]}
    if isinstance(rep, TrialReport):
        v = rep.verdict
        out.update(video=None if rep.video is None else str(rep.video),
                   verdict={"level": v.level, "headline": v.headline,
                            "findings": [{"level": f.level, "what": f.what, "todo": f.todo} for f in v.findings]},
                   key_frames=[{"frame": int(k.frame), "reasons": list(k.reasons)} for k in rep.key_frames])
    return out


def _safe(name: str) -> str:
    return name.replace("/", "__").replace("@", "-")


def report_trial(fit_or_trial: str, *, store: Path | None = None, out: Path | None = None,
                 body_model: str = "default", video_frames: int = 90, progress=None) -> TrialReport:
    """Report on a fit (by fit id, or the newest fit of a trial id) from the lab store."""
    from body.loaders import load_body_arrays
    from fit import read_fit
    from mocap_ingest.store import Store

    with Store.open(store, create=False) as st:
        try:
            rec = st.fit(fit_or_trial)
        except NotFoundError:
            rec = st.latest_fits().get(fit_or_trial)
            if rec is None:
                raise NotFoundError(f"no fit or fitted trial {fit_or_trial!r} in the store", path=st.root,
                                    hint="'sportscap fit TRIAL --store ...' makes one") from None
        fit = read_fit(st.fit_path(rec.fit_id))
        trial = st.load_trial(rec.trial_id, rec.revision)
    model = load_body_arrays(body_model)
    folder = out or Path("reports") / _safe(rec.trial_id)
    return write_trial_report(fit, trial, model, folder, video_frames=video_frames, progress=progress)


def report_prior(spec: str, *, registry: Path | None = None, out: Path | None = None,
                 body_model: str = "default", progress=None) -> PriorReport:
    """Report on a prior from the registry (name@version) or a file."""
    import priors

    space = priors.load(spec, registry=registry)
    bm = None
    if space.representation in ("smpl_body", "smpl_full"):
        from body.loaders import load_body_model

        bm = load_body_model(body_model)
    folder = out or Path("reports") / _safe(f"{space.name}@{space.version}")
    return write_prior_report(space, folder, bm, progress=progress)
