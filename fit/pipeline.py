"""Fit trials end to end: layout matching, subject calibration (cached per subject), chunked resumable
stage 2, residuals and outlier flags, the `Fit` result. `fit_store` adds the lab store: idempotency by
config hash, calibration files reused by all of a subject's trials, chunks kept across a kill."""
from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import logging
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import h5py
import numpy as np

from body.arrays import SMPLArrays
from body.markers import MarkerLayout, resolve_layout
from core.atomic import atomic_path, atomic_write_bytes
from core.errors import NotFoundError, SportscapError, UserInputError
from core.h5format import H5Format, check_stamp, write_stamp
from core.text import count
from core.version import __version__
from fit.bodies import BodyGroups, group_bodies, rigid_distances
from fit.calibrate import CalibrationInput, SubjectCalibration, calibrate_subject, calibration_steps
from fit.config import FitConfig
from fit.prior import PosePrior, default_pose_prior
from fit.result import Fit, quality_summary
from body.kinematics import BodyShape, build_marker_rig
from body.rotations import rotmat_to_rotvec
from fit.track import Carry, TrackResult, markers, track_frames
from mocap_ingest.trial import Trial

__all__ = ["FITTER_VERSION", "FitOutcome", "BodyPlan", "session_layout", "fit_trials", "fit_store", "plan_store_fits",
           "target_records", "split_bodies", "subject_key", "trial_inputs"]

log = logging.getLogger(__name__)
FITTER_VERSION = 2          # bump when the same inputs and config would give different numbers
Progress = Callable[[int, int], None]


# What decided a fit's layout (the summary's "layout_source"): --layout, else the session's declared
# marker_set, and only for files ingested without a manifest the best match for their labels.
LAYOUT_FROM_OPTION = "--layout"
LAYOUT_FROM_SESSION = "session marker_set"
LAYOUT_FROM_LABELS = "best match for the labels (no session marker_set)"


def session_layout(layout: MarkerLayout | str | Path | None, marker_set: str | None, session_folder: Path | None,
                   trial_labels: Sequence[str], model: SMPLArrays,
                   model_ref: str | None = None) -> tuple[MarkerLayout, str]:
    """The layout for one session's trials and what decided it (one of the LAYOUT_FROM_* texts); every layout
    goes through body.markers.resolve_layout (format, version and body model checked)."""
    if layout is not None:
        return resolve_layout(layout, model, model_ref=model_ref), LAYOUT_FROM_OPTION
    if not marker_set:
        return resolve_layout(None, model, labels=trial_labels, model_ref=model_ref), LAYOUT_FROM_LABELS
    from body.markers import LayoutMismatchError, best_layout_for, canonical_label

    try:
        spec = resolve_layout(marker_set, model, base_dir=session_folder, model_ref=model_ref)
    except SportscapError as exc:  # say that the session's declaration is what failed, and how to go on
        hint = exc.hint if isinstance(exc, LayoutMismatchError) else (
            "fix marker_set in session.toml and ingest the session again, or pass --layout NAME_OR_FILE")
        raise type(exc)(f"the session's marker_set {marker_set!r}: {exc.message}", path=exc.path,
                        hint=hint) from None
    # a declaration that covers fewer of the markers than a standard set would is worth a word, not a switch
    best, matched, _ = best_layout_for(list(trial_labels))
    covered = len(set(spec.labels) & {canonical_label(x) for x in trial_labels})
    if best != spec.name and len(matched) > covered:
        log.warning("the session declares marker_set %r, which covers %d of the trial's markers; %s would cover %d "
                    "(fitting with the declared one; --layout overrides it)", marker_set, covered, best, len(matched))
    return spec, LAYOUT_FROM_SESSION


def _session_folder(manifest: dict[str, Any] | None, records: Sequence[Any]) -> Path | None:
    """The folder of an ingested session.toml (what a relative marker_set file is relative to): an ingested
    file's source path less the path session.toml gives it."""
    files = [Path(f) for t in (manifest or {}).get("trials", []) for f in t.get("files", [])]
    for r in records:
        src = Path(r.source)
        for f in files:
            n = len(f.parts)
            if n and src.parts[-n:] == f.parts:
                return src.parents[n - 1]
    return None


def trial_inputs(trial: Trial, layout: MarkerLayout) -> tuple[np.ndarray, np.ndarray]:
    """The trial's markers in layout order: obs (T, M, 3) m (NaN where missing), vis (T, M) bool."""
    T = trial.num_frames
    M = len(layout.labels)
    obs = np.full((T, M, 3), np.nan)
    col = {l: i for i, l in enumerate(trial.labels)}
    for m, label in enumerate(layout.labels):
        if label in col:
            obs[:, m] = trial.markers[:, col[label]]
            obs[trial.missing[:, col[label]], m] = np.nan
    vis = np.all(np.isfinite(obs), axis=2)
    return obs, vis


@dataclass(frozen=True)
class FitOutcome:
    trial_id: str
    fit_id: str | None
    status: str                  # fitted | unchanged
    frames: int
    seconds: float
    frames_per_s: float | None
    summary: dict[str, Any]
    calibration_group: tuple[str, ...] = ()   # the trials stage 1 calibrated this body from
    notes: tuple[str, ...] = ()               # how the subject's trials were split into bodies, when they were


def _save_chunk(path: Path, tr: TrackResult) -> None:
    buf = io.BytesIO()
    np.savez(buf, R=tr.R, trans=tr.trans, valid=tr.valid)
    atomic_write_bytes(path, buf.getvalue())


def _load_chunk(path: Path) -> TrackResult | None:
    try:
        with np.load(path, allow_pickle=False) as d:
            return TrackResult(d["R"], d["trans"], d["valid"])
    except (OSError, ValueError, KeyError):  # a damaged chunk is recomputed
        return None


def fit_trial(
    shape: BodyShape,
    calib: SubjectCalibration,
    trial: Trial,
    layout: MarkerLayout,
    prior: PosePrior,
    cfg: FitConfig,
    *,
    trial_id: str = "",
    work_dir: Path | None = None,
    progress: Progress | None = None,
    config_record: dict[str, Any] | None = None,
    layout_source: str | None = None,
) -> Fit:
    """Stage 2 on one trial with a calibrated subject; finished chunks go to `work_dir` and are reused."""
    obs, vis = trial_inputs(trial, layout)
    times = trial.times
    T, M = vis.shape
    rig = build_marker_rig(shape, calib.betas, calib.anchors, calib.points)
    J = rig.num_joints
    R = np.full((T, J, 3, 3), np.nan)
    trans = np.full((T, 3), np.nan)
    valid = np.zeros(T, dtype=bool)
    carry: Carry | None = None
    t0 = time.perf_counter()
    computed = 0
    C = cfg.chunk_frames
    told = -1  # the last `done` reported
    for c, s in enumerate(range(0, T, C)):
        e = min(T, s + C)
        path = work_dir / f"chunk-{c:05d}.npz" if work_dir is not None else None
        tr = _load_chunk(path) if path is not None and path.is_file() else None
        if tr is None or len(tr.valid) != e - s:
            within = None
            if progress is not None:
                # Reports start at the first computed chunk (resumed chunks before it do not count towards a
                # rate), move within the chunk and reach its end only once it is saved (a kill loses no report).
                progress(s, T)
                within = lambda k, n, s=s, e=e: progress(s + min(e - s - 1, (e - s) * k // max(n, 1)), T)
            tr = track_frames(rig, obs[s:e], vis[s:e], times[s:e], prior, cfg, carry, progress=within)
            computed += e - s
            if path is not None:
                _save_chunk(path, tr)
            if progress is not None:
                progress(e, T)
                told = e
        R[s:e], trans[s:e], valid[s:e] = tr.R, tr.trans, tr.valid
        nxt = tr.carry(times[s:e])
        carry = nxt if nxt is not None else carry
    if progress is not None and told != T:  # the last chunks were resumed from disk
        progress(T, T)
    seconds = time.perf_counter() - t0
    x = np.full((T, M, 3), np.nan)
    if valid.any():
        x[valid] = markers(rig, R[valid], trans[valid], cfg)
    res = np.linalg.norm(x - obs, axis=2) * 1000.0
    res = np.where(vis & valid[:, None], res, np.nan)
    outlier = np.nan_to_num(res, nan=0.0) > cfg.outlier_mm
    poses = np.full((T, J, 3), np.nan)
    if valid.any():
        poses[valid] = rotmat_to_rotvec(R[valid])
    summary = quality_summary(res, outlier, valid, layout.labels, calib.betas, shape.height(calib.betas), extra={
        "stage1_seconds": round(calib.seconds, 3), "stage1_residual_median_mm": calib.residual_mm,
        "stage2_seconds": round(seconds, 3),
        "stage2_frames_per_s": round(computed / seconds, 1) if computed and seconds > 0 else None,
        "layout": layout.name, "layout_source": layout_source, "markers_in_layout": M,
        "markers_never_seen": [l for l, v in zip(layout.labels, vis.any(axis=0)) if not v],
        "trial_labels_ignored": sorted(set(trial.labels) - set(layout.labels)),
    })
    return Fit(
        trial_id=trial_id, subject=trial.subject, rate_hz=float(trial.rate_hz), betas=calib.betas, poses=poses,
        trans=trans, frame_valid=valid, marker_labels=layout.labels, marker_residual_mm=res, outlier=outlier,
        marker_anchors=calib.anchors, marker_points=calib.points, marker_drift_mm=calib.drift_m * 1000.0,
        layout_vertex_ids=np.asarray(layout.vertex_ids), layout_name=layout.name,
        body_model_id=shape.model.model_id, body_model_digest=shape.model.digest, events=tuple(trial.events),
        config=config_record if config_record is not None else {"fit": cfg.to_dict()}, summary=summary,
        code_version=f"sportscap {__version__} fitter {FITTER_VERSION}",
    )


def calibrate_trials(shape: BodyShape, trials: Sequence[Trial], layout: MarkerLayout, prior: PosePrior,
                     cfg: FitConfig, static: Sequence[bool] | None = None,
                     progress: Progress | None = None) -> SubjectCalibration:
    """Stage 1 over one subject's trials (static ones flagged in `static`); progress as `calibrate_subject`'s."""
    V = shape.model.num_vertices
    if len(layout.vertex_ids) and (layout.vertex_ids.min() < 0 or layout.vertex_ids.max() >= V):
        raise UserInputError(f"layout {layout.name!r} names vertices up to {int(layout.vertex_ids.max())} but body "
                             f"model {shape.model.model_id} has {V}", hint="use a layout made for this body model")
    inputs = []
    for i, t in enumerate(trials):
        obs, vis = trial_inputs(t, layout)
        inputs.append(CalibrationInput(obs, vis, t.times, bool(static[i]) if static is not None else False))
    if not any(inp.vis.any() for inp in inputs):
        raise UserInputError(f"no marker of layout {layout.name!r} is present in the trial(s)",
                             hint="pick the layout with --layout")
    try:
        return calibrate_subject(shape, inputs, layout.labels, layout.vertex_ids, layout.offsets_m, prior, cfg,
                                 progress=progress)
    except ValueError as exc:
        raise UserInputError(f"cannot calibrate the subject: {exc}") from None


def fit_trials(model: SMPLArrays, trials: Sequence[Trial], layout: MarkerLayout | str | Path | None = None,
               cfg: FitConfig | None = None, prior: PosePrior | None = None, static: Sequence[bool] | None = None,
               progress: Progress | None = None) -> list[Fit]:
    """Fit one subject's trials in memory (no store): one calibration, then stage 2 per trial. layout: as
    body.markers.resolve_layout takes it (None = the best match for the first trial's labels)."""
    cfg = cfg or FitConfig()
    shape = BodyShape.from_model(model, cfg.num_betas)
    prior = prior or default_pose_prior(model.num_joints)
    spec = resolve_layout(layout, model, labels=trials[0].labels)
    calib = calibrate_trials(shape, trials, spec, prior, cfg, static)
    return [fit_trial(shape, calib, t, spec, prior, cfg, trial_id=str(i), progress=progress)
            for i, t in enumerate(trials)]


# ---------------------------------------------------------------- who is one body
def subject_key(rec: Any) -> str | None:
    """The subject identity a stored trial was ingested with (manifest athlete, label prefix, SUBJECTS, file
    name; None: nothing names the person). Trials ingested before identities were recorded: the prefix, else
    the session manifest's athlete."""
    details = rec.summary.get("details", {}) if isinstance(rec.summary, dict) else {}
    if "subject_source" in details:
        return details.get("subject_id")
    return rec.subject if rec.subject is not None else rec.athlete


def split_bodies(recs: Sequence[Any], trials: dict[str, Trial], subject: str | None) -> BodyGroups:
    """Split one subject's stored trials into bodies by their rigid marker distances (`bodies`); statics
    first, so a body's reference is its standing trial. Unidentified trials (subject None) are pooled only
    when the check shows one body."""
    order = sorted(range(len(recs)), key=lambda i: (recs[i].kind != "static", recs[i].trial_id))
    dist = [rigid_distances(trials[recs[i].trial_id].markers, trials[recs[i].trial_id].labels,
                            trials[recs[i].trial_id].missing) for i in order]
    split = group_bodies([recs[i].trial_id for i in order], dist, identified=subject is not None)
    groups = tuple(tuple(sorted(order[j] for j in g)) for g in split.groups)   # members in store order
    notes = split.notes
    if len(groups) > 1:
        who = f"subject {subject}" if subject is not None else "trials without a subject id"
        said = "; ".join("[" + ", ".join(recs[i].trial_id for i in g) + "]" for g in groups)
        notes = (f"{who} of session {recs[0].session_id}: {len(groups)} bodies, calibrated separately: {said}",) + notes
    return BodyGroups(groups, notes)


# ---------------------------------------------------------------- calibration cache files
CALIBRATION_FORMAT = H5Format("sportscap.fit-calibration", 1, "fit calibration cache", keys=("encoding", "version"))


def write_calibration(path: Path, calib: SubjectCalibration) -> None:
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            write_stamp(f.attrs, CALIBRATION_FORMAT)
            for name in ("betas", "anchors", "points", "layout_vertex_ids", "skin_m", "drift_m"):
                f.create_dataset(name, data=np.asarray(getattr(calib, name)))
            f.attrs["labels"] = json.dumps(list(calib.labels))
            f.attrs["frames"] = json.dumps([list(x) for x in calib.frames])
            f.attrs["residual_mm"] = calib.residual_mm
            f.attrs["seconds"] = calib.seconds


def read_calibration(path: Path) -> SubjectCalibration | None:
    try:
        with h5py.File(path, "r") as f:
            check_stamp(f.attrs, CALIBRATION_FORMAT, path=path, format_error=SportscapError)
            arr = {n: f[n][()] for n in ("betas", "anchors", "points", "layout_vertex_ids", "skin_m", "drift_m")}
            return SubjectCalibration(labels=tuple(json.loads(f.attrs["labels"])),
                                      frames=tuple(tuple(x) for x in json.loads(f.attrs["frames"])),
                                      residual_mm=float(f.attrs["residual_mm"]), seconds=float(f.attrs["seconds"]),
                                      **arr)
    except (OSError, KeyError, ValueError, SportscapError):  # any doubt is a cache miss: calibrate again
        return None


def target_records(store, target: str) -> list:
    """The stored trial `target`, or every trial of session `target` (NotFoundError otherwise)."""
    ids = {r.trial_id for r in store.trials()}
    if target in ids:
        return [store.trial(target)]
    records = store.trials(target)
    if not records:
        raise NotFoundError(f"no trial or session {target!r} in the store", path=store.root,
                            hint="'sportscap session list' shows what is stored")
    return records


@dataclass(frozen=True)
class BodyPlan:
    """One body's share of a `fit_store` run: the trials calibrated together, those asked for, and the
    identity (calibration key, config record) their fits get. `fit.distributed` runs the same plans."""

    session_id: str
    body: tuple           # every stored trial of this body (store order): stage 1 calibrates from them all
    asked: tuple          # the ones to fit
    trials: dict          # trial_id -> Trial (of `body`)
    notes: tuple[str, ...]
    who: str
    spec: MarkerLayout
    layout_source: str
    calib_key: str
    record: dict

    @property
    def group(self) -> tuple[str, ...]:
        return tuple(r.trial_id for r in self.body)


def plan_store_fits(store, records: Sequence[Any], *, model: SMPLArrays, body_model: str,
                    layout: MarkerLayout | str | Path | None, cfg: FitConfig, prior: PosePrior) -> list[BodyPlan]:
    """Group `records` by session and subject, split each subject into bodies, and give each body its
    layout, calibration key and config record (what `fit_store` and `fit.distributed` both fit)."""
    digest = model.digest
    groups: dict[tuple[str, str | None], list] = {}
    for r in records:
        groups.setdefault((r.session_id, subject_key(r)), []).append(r)
    work_items = []
    for (session_id, subject), asked in groups.items():
        # The calibration uses every trial of the subject in the session, even when one trial is asked for,
        # but only those that measure as one body (`bodies`): one calibration per body.
        subject_recs = [r for r in store.trials(session_id) if subject_key(r) == subject]
        loaded = {r.trial_id: store.load_trial(r.trial_id) for r in subject_recs}
        split = split_bodies(subject_recs, loaded, subject)
        for k, members in enumerate(split.groups):
            body = [subject_recs[i] for i in members]   # store order, as before the split
            ids = {r.trial_id for r in body}
            recs = [r for r in asked if r.trial_id in ids]
            if recs:
                who = subject or f"the trials of session {session_id} without a subject id"
                if len(split.groups) > 1:
                    who += f" (body {k + 1} of {len(split.groups)})"
                work_items.append((session_id, body, recs, {r.trial_id: loaded[r.trial_id] for r in body},
                                   split.notes, who))
    plans = []
    for session_id, allrecs, recs, trials, notes, who in work_items:
        marker_set = recs[0].marker_set
        folder = (_session_folder(store.session(session_id).manifest, allrecs)
                  if marker_set and layout is None else None)
        spec, layout_source = session_layout(layout, marker_set, folder, next(iter(trials.values())).labels,
                                             model, body_model)
        calib_key = hashlib.sha256(json.dumps({
            "trials": sorted(r.sha256 + f"@{r.revision}" for r in allrecs), "model": digest,
            "layout": spec.digest, "cfg": cfg.identity(), "fitter": FITTER_VERSION, "prior": prior.name,
        }, sort_keys=True).encode()).hexdigest()[:20]
        record = {"fit": cfg.identity(), "fitter_version": FITTER_VERSION, "body_model": model.model_id,
                  "body_model_digest": digest, "layout": spec.name, "layout_digest": spec.digest,
                  "calibration": calib_key, "prior": prior.name}
        plans.append(BodyPlan(session_id, tuple(allrecs), tuple(recs), trials, tuple(notes), who, spec,
                              layout_source, calib_key, record))
    return plans


def fit_store(
    store_dir: str | Path | None,
    target: str,
    *,
    body_model: str = "default",
    layout: MarkerLayout | str | Path | None = None,
    cfg: FitConfig | None = None,
    prior: PosePrior | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    model: SMPLArrays | None = None,
    calibration: Callable[[str, int, int], None] | None = None,
) -> list[FitOutcome]:
    """Fit a stored trial or every trial of a stored session; returns one outcome per trial.

    progress(trial_id, frames done, frames) reports stage 2 (`fit_trial`); calibration(text, done, total) reports
    each stage-1 calibration that runs (one at a time): done 0 opens it with 'calibrating Athlete01: 3 trials,
    939 frames', done == total closes it with what came out ('calibrated Athlete01: ... 24 key frames ...').

    Same trial revisions, body model, layout and config as a stored fit = nothing recomputed
    (status "unchanged"). Subject calibrations and finished stage-2 chunks live under STORE/fitwork/.
    """
    from mocap_ingest.store import Store

    cfg = cfg or FitConfig()
    if model is None:
        from body.loaders import load_body_arrays
        model = load_body_arrays(body_model)
    shape = BodyShape.from_model(model, cfg.num_betas)
    prior = prior or default_pose_prior(model.num_joints)
    digest = model.digest
    outcomes: list[FitOutcome] = []
    with Store.open(store_dir, create=False) as store:
        records = target_records(store, target)
        for plan in plan_store_fits(store, records, model=model, body_model=body_model, layout=layout, cfg=cfg,
                                    prior=prior):
            allrecs, recs, trials, notes, who = plan.body, plan.asked, plan.trials, plan.notes, plan.who
            group, spec, layout_source, calib_key, record = (plan.group, plan.spec, plan.layout_source,
                                                              plan.calib_key, plan.record)
            chash = store.config_hash(record)
            todo = []
            for r in recs:
                existing = store.find_fit(r.trial_id, chash)
                if existing:
                    outcomes.append(FitOutcome(r.trial_id, existing, "unchanged", r.frames, 0.0, None,
                                               store.fit(existing).summary, group, notes))
                else:
                    todo.append(r)
            if not todo:
                continue
            work = store.root / "fitwork"
            cpath = work / f"calib-{calib_key}.h5"
            calib = read_calibration(cpath) if cpath.is_file() else None
            if calib is None:
                said = None
                if calibration is not None:
                    # one step more than stage 1 reports: the last report is the result, after it is saved
                    steps = calibration_steps(len(allrecs), cfg) + 1
                    said = f"calibrating {who}: {count(len(allrecs), 'trial')}, {sum(r.frames for r in allrecs)} frames"
                    calibration(said, 0, steps)
                calib = calibrate_trials(shape, [trials[r.trial_id] for r in allrecs], spec, prior, cfg,
                                         [r.kind == "static" for r in allrecs],
                                         progress=(lambda d, n: calibration(said, d, n + 1)) if said else None)
                write_calibration(cpath, calib)
                if said is not None:
                    calibration(f"calibrated {who}: {count(len(allrecs), 'trial')}, {len(calib.frames)} key frames, residual "
                                f"median {calib.residual_mm:.1f} mm, {calib.seconds:.1f} s", steps, steps)
            for r in todo:
                wdir = work / f"{r.trial_id}-{chash[:16]}"
                wdir.mkdir(parents=True, exist_ok=True)
                t0 = time.perf_counter()
                cb = (lambda d, n, _id=r.trial_id: progress(_id, d, n)) if progress else None
                fit = fit_trial(shape, calib, trials[r.trial_id], spec, prior, cfg, trial_id=r.trial_id,
                                work_dir=wdir, progress=cb, layout_source=layout_source,
                                config_record={**record, "fit_config": cfg.to_dict(), "layout_source": layout_source})
                fit = dataclasses.replace(fit, summary={**fit.summary, "calibration_group": list(group),
                                                        "calibration_notes": list(notes)})
                out = wdir / "fit.h5"
                from fit.fit_io import write_fit
                write_fit(out, fit)
                fit_id = store.add_fit(r.trial_id, out, record, fit.summary, digest)
                shutil.rmtree(wdir, ignore_errors=True)
                dt = time.perf_counter() - t0
                outcomes.append(FitOutcome(r.trial_id, fit_id, "fitted", fit.num_frames, dt,
                                           fit.num_frames / dt if dt > 0 else None, fit.summary, group, notes))
    return outcomes
