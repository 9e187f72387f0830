"""Inputs of a prior build: `PoseSequence` (one fitted trial) and loaders that make them.

A build never waits for the fitter: anything that yields `PoseSequence`s can feed it. Annotation files are
read by `mocap_ingest.annotation` (the one parser; the store keeps them parsed at ingest). Loaders here:
- `sequences_from_npz_folder(folder)`: AMASS-style `.npz` fits with optional side files;
- `sequences_from_store(store_dir, sport)`: the fitter's fits in the lab store;
- `sequence_from_fit(fit, ...)`: one in-memory `Fit` (or a slice of it).
"""
from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core.errors import MissingFileError
from mocap_ingest.annotation import Interval, load_annotation
from mocap_ingest.errors import AnnotationError
from mocap_ingest.trial import Event
from priors.errors import PriorError

log = logging.getLogger(__name__)

NUM_SMPL_JOINTS = 24


@dataclass(frozen=True, eq=False)
class PoseSequence:
    """One fitted trial, as the prior build reads it. T frames, S shape coefficients.

    poses:        (T, 24, 3) float64, axis-angle radians, SMPL joint order (joint 0 = global orientation).
    valid:        (T,) bool: the fitter's own per-frame validity (an input of the quality gate).
    residual_mm:  (T,) float64, mm: fit residual per frame (NaN where unknown; unknown passes the gate).
    outlier_frac: (T,) float64 in [0, 1]: fraction of markers flagged as outliers (NaN where unknown).
    rate_hz:      frames per second.
    events:       C3D events (frames relative to the first stored frame), used for sub-motion labels.
    betas:        (S,) float64 shape coefficients of the athlete.
    body_model_digest: `SMPLArrays.digest` of the model the poses were fitted with ("" when unknown).
    intervals:    labels from a per-trial annotation file, or None when the trial has none.
    trial_label:  one sub-motion for the whole trial (lowest precedence), or None.
    """

    poses: np.ndarray
    valid: np.ndarray
    residual_mm: np.ndarray
    outlier_frac: np.ndarray
    rate_hz: float
    athlete: str
    session_id: str
    trial_id: str
    fit_id: str
    content_hash: str
    events: tuple[Event, ...] = ()
    betas: np.ndarray = field(default_factory=lambda: np.zeros(10))
    body_model_digest: str = ""
    body_model_id: str = ""
    intervals: tuple[Interval, ...] | None = None
    trial_label: str | None = None
    fitter_config: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        T = self.poses.shape[0]
        if self.poses.ndim != 3 or self.poses.shape[1:] != (NUM_SMPL_JOINTS, 3):
            raise PriorError(f"trial {self.trial_id}: poses have shape {self.poses.shape}, expected (T, 24, 3)")
        for name in ("valid", "residual_mm", "outlier_frac"):
            if np.shape(getattr(self, name)) != (T,):
                raise PriorError(f"trial {self.trial_id}: {name} has shape {np.shape(getattr(self, name))}, "
                                 f"expected ({T},)")
        if not self.rate_hz > 0:
            raise PriorError(f"trial {self.trial_id}: rate_hz must be > 0, got {self.rate_hz}")

    @property
    def num_frames(self) -> int:
        return int(self.poses.shape[0])


def make_sequence(poses: np.ndarray, *, athlete: str, trial_id: str, rate_hz: float = 120.0,
                  session_id: str = "", fit_id: str | None = None, **kw) -> PoseSequence:
    """A `PoseSequence` with defaults for the per-frame arrays (all valid, residuals unknown).

    poses: (T, 24, 3) or (T, 72) radians. The content hash defaults to sha256 of the poses' float64 bytes.
    """
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim == 2 and p.shape[1] == 3 * NUM_SMPL_JOINTS:
        p = p.reshape(-1, NUM_SMPL_JOINTS, 3)
    T = p.shape[0]
    kw.setdefault("valid", np.ones(T, dtype=bool))
    kw.setdefault("residual_mm", np.full(T, np.nan))
    kw.setdefault("outlier_frac", np.full(T, np.nan))
    kw.setdefault("content_hash", hashlib.sha256(np.ascontiguousarray(p).tobytes()).hexdigest())
    return PoseSequence(poses=p, rate_hz=float(rate_hz), athlete=athlete, session_id=session_id,
                        trial_id=trial_id, fit_id=fit_id or trial_id, **kw)


# ---------------------------------------------------------------------------------------------- events side files

def _load_events(path: Path) -> tuple[Event, ...]:
    try:
        items = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise AnnotationError(f"not valid JSON: {exc}", path=path)
    if isinstance(items, dict):
        items = items.get("events", [])
    events = []
    for i, it in enumerate(items):
        try:
            frame = int(it["frame"])
            events.append(Event(label=str(it["label"]), context=str(it.get("context", "")), frame=frame,
                                time_s=float(it.get("time_s", np.nan))))
        except (KeyError, TypeError, ValueError):
            raise AnnotationError(f"event {i} needs 'label' and integer 'frame'", path=path)
    return tuple(events)


# ---------------------------------------------------------------------------------------------- npz folder

def _side_file(npz: Path, kind: str) -> Path | None:
    stem = npz.name[:-4]
    for suffix in (".csv", ".json"):
        cand = npz.with_name(f"{stem}.{kind}{suffix}")
        if cand.exists():
            return cand
    return None


def read_npz_fit(path: str | Path, root: str | Path | None = None, body_model_digest: str = "",
                 body_model_id: str = "") -> PoseSequence:
    """One AMASS-style fit file -> PoseSequence.

    Keys: `poses` (T, 72) (or (T, 156) SMPL-H: body joints 0..21 kept, hand joints 22, 23 set to zero),
    `betas`, `mocap_framerate` (Hz); optional `valid`, `residual_mm`, `outlier_frac` (T,), `athlete`,
    `session_id`, `submotion` (whole-trial label). Side files beside `X.npz`: `X.labels.csv|json`
    (annotation), `X.events.json` ([{"label", "frame", "context"}]). Athlete: the `athlete` key, else the
    name of the file's folder when it is below `root`, else the file name up to its first '_'.
    """
    path = Path(path)
    raw = path.read_bytes()
    if not raw.startswith(b"PK"):
        raise PriorError("not a .npz file (no zip header)", path=path)
    data = {}
    try:
        with np.load(io.BytesIO(raw), allow_pickle=False) as z:
            for k in z.files:
                try:
                    data[k] = z[k]
                except ValueError:  # a pickled object array (some AMASS files store `gender` so): never unpickled
                    log.debug("%s: skipping pickled key %s", path, k)
    except (ValueError, OSError, EOFError) as exc:
        raise PriorError(f"not a readable .npz fit: {exc}", path=path)
    if "poses" not in data:
        raise PriorError("fit file has no 'poses' array", path=path, hint="AMASS-style fits store poses (T, 72)")
    poses = np.asarray(data["poses"], dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] not in (72, 156):
        raise PriorError(f"'poses' has shape {poses.shape}, expected (T, 72) or (T, 156)", path=path)
    if poses.shape[1] == 156:  # SMPL-H: 22 body joints + hands; SMPL's hand joints 22/23 have no counterpart,
        # except in our own exports, which keep them in `smpl_hand_pose` (T, 6)
        hands = np.asarray(data.get("smpl_hand_pose", np.zeros((poses.shape[0], 6))), dtype=np.float64)
        if hands.shape != (poses.shape[0], 6):
            raise PriorError(f"'smpl_hand_pose' has shape {hands.shape}, expected ({poses.shape[0]}, 6)", path=path)
        poses = np.concatenate([poses[:, :66], hands], axis=1)
    T = poses.shape[0]
    rate = float(data.get("mocap_framerate", data.get("mocap_frame_rate", 120.0)))
    root = Path(root) if root is not None else path.parent
    rel = path.relative_to(root) if path.is_relative_to(root) else Path(path.name)
    if "athlete" in data:
        athlete = str(data["athlete"])
    elif len(rel.parts) > 1:
        athlete = rel.parts[-2]
    else:
        athlete = path.name[:-4].split("_")[0]
    intervals, label = None, None
    ann = _side_file(path, "labels")
    if ann is not None:
        a = load_annotation(ann)
        intervals, label = a.intervals, a.label
    if label is None and "submotion" in data:
        label = str(data["submotion"])
    ev = _side_file(path, "events")
    events = _load_events(ev) if ev is not None and ev.suffix == ".json" else ()

    def per_frame(key: str, default):
        arr = np.asarray(data[key]) if key in data else default
        if arr.shape != (T,):
            raise PriorError(f"'{key}' has shape {arr.shape}, expected ({T},)", path=path)
        return arr

    trial_id = rel.as_posix()[:-4]
    return PoseSequence(
        poses=poses.reshape(T, NUM_SMPL_JOINTS, 3),
        # `frame_valid` is what `fit export` writes (its invalid frames hold the nearest valid frame's values)
        valid=per_frame("valid", per_frame("frame_valid", np.ones(T, dtype=bool))).astype(bool),
        residual_mm=per_frame("residual_mm", np.full(T, np.nan)).astype(np.float64),
        outlier_frac=per_frame("outlier_frac", np.full(T, np.nan)).astype(np.float64),
        rate_hz=rate, athlete=athlete,
        session_id=str(data["session_id"]) if "session_id" in data else (rel.parts[0] if len(rel.parts) > 2 else ""),
        trial_id=trial_id, fit_id=trial_id, content_hash=hashlib.sha256(raw).hexdigest(),
        events=events, betas=np.asarray(data.get("betas", np.zeros(10)), dtype=np.float64).reshape(-1),
        body_model_digest=body_model_digest, body_model_id=body_model_id or str(data.get("surface_model_type", "")),
        intervals=intervals, trial_label=label,
    )


def sequences_from_npz_folder(folder: str | Path, *, body_model_digest: str = "",
                              body_model_id: str = "") -> list[PoseSequence]:
    """Every `*.npz` under `folder` (recursively, sorted) as PoseSequences; see `read_npz_fit`."""
    folder = Path(folder)
    if not folder.is_dir():
        raise MissingFileError("fits folder not found", path=folder)
    files = sorted(folder.rglob("*.npz"))
    if not files:
        raise MissingFileError("no .npz fits in folder", path=folder,
                               hint="expected AMASS-style files with 'poses' (T, 72), 'betas', 'mocap_framerate'")
    return [read_npz_fit(f, folder, body_model_digest, body_model_id) for f in files]


# ---------------------------------------------------------------------------------------------- lab store

def sequences_from_store(store_dir: str | Path, sport: str, *, session_id: str | None = None) -> list[PoseSequence]:
    """The fits in the lab store of trials whose session's sport is `sport`, as PoseSequences.

    One fit per trial: the newest (a trial fitted with several configs would otherwise count twice); static
    (calibration) trials are left out.
    Labels: the trial's annotation from its session manifest (as parsed at ingest, `TrialRecord.annotation`),
    else the fit's C3D events. Per-frame gate inputs: `frame_valid`, the mean residual over visible non-outlier
    markers (mm) and the outlier share among visible markers.
    """
    from fit import read_fit
    from mocap_ingest.store import Store

    sport_key = sport.strip().lower()
    out = []
    with Store.open(store_dir, create=False) as store:
        latest = store.latest_fits(session_id)
        other_sports = set()
        for rec in latest.values():
            trial = store.trial(rec.trial_id, rec.revision)
            if trial.kind == "static":  # calibration poses, not sport motion
                continue
            if (trial.sport or "").strip().lower() != sport_key:
                other_sports.add(trial.sport or "none")
                continue
            out.append(_sequence_from_fit(rec, trial, read_fit(store.fit_path(rec.fit_id))))
    if not out:
        found = f" (fits found for: {', '.join(sorted(other_sports))})" if other_sports else " (no fits at all)"
        raise PriorError(f"the store has no fits of {sport} trials{found}", path=store_dir,
                         hint="fit the trials first: sportscap fit SESSION")
    return sorted(out, key=lambda q: (q.session_id, q.trial_id))


def _sequence_from_fit(rec, trial, fit) -> PoseSequence:
    """Adapter from the store's FitRecord + TrialRecord and the fitter's `Fit` to a PoseSequence."""
    ann = trial.annotation
    intervals, label = (ann.intervals, ann.label) if ann is not None else (None, None)
    return sequence_from_fit(fit, athlete=str(trial.athlete or fit.subject or trial.subject or trial.session_id),
                             session_id=rec.session_id, trial_id=rec.trial_id, fit_id=rec.fit_id,
                             content_hash=rec.sha256, body_model_digest=rec.body_model_digest,
                             intervals=intervals, trial_label=label, fitter_config=dict(rec.config or {}))


def sequence_from_fit(fit, *, athlete: str, trial_id: str, session_id: str = "", frames: slice | None = None,
                      fit_id: str | None = None, content_hash: str | None = None,
                      body_model_digest: str | None = None, **kw) -> PoseSequence:
    """A fitter `Fit` (or its `frames` slice, e.g. one repetition of a long trial; event frames are then
    relative to the slice) as a PoseSequence. Per-frame gate inputs: `frame_valid`, the mean residual over
    visible non-outlier markers (mm) and the outlier share among visible markers. `kw`: labels (intervals,
    trial_label) and `fitter_config`."""
    sl = frames if frames is not None else slice(None)
    poses = np.asarray(fit.poses, dtype=np.float64)[sl, :NUM_SMPL_JOINTS]
    res = np.asarray(fit.marker_residual_mm, dtype=np.float64)[sl]
    outl = np.asarray(fit.outlier, dtype=bool)[sl]
    visible = np.isfinite(res)
    good = visible & ~outl
    n_good = good.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        residual = np.where(n_good > 0, np.where(good, res, 0.0).sum(axis=1) / np.maximum(n_good, 1), np.nan)
        outlier_frac = np.where(visible.sum(axis=1) > 0, (outl & visible).sum(axis=1) / visible.sum(axis=1), np.nan)
    start, stop, _ = sl.indices(len(fit.poses))
    events = tuple(fit.events) if frames is None else tuple(
        dataclasses.replace(e, frame=e.frame - start) for e in fit.events if start <= e.frame < stop)
    if content_hash is None:
        content_hash = hashlib.sha256(np.ascontiguousarray(poses).tobytes()).hexdigest()
    return PoseSequence(
        poses=poses, valid=np.asarray(fit.frame_valid, dtype=bool)[sl], residual_mm=residual,
        outlier_frac=outlier_frac, rate_hz=float(fit.rate_hz), athlete=athlete, session_id=session_id,
        trial_id=trial_id, fit_id=fit_id or trial_id, content_hash=content_hash, events=events,
        betas=np.asarray(fit.betas, dtype=np.float64).reshape(-1),
        body_model_digest=fit.body_model_digest if body_model_digest is None else body_model_digest,
        body_model_id=fit.body_model_id, **kw)


__all__ = [
    "PoseSequence",
    "make_sequence",
    "sequence_from_fit",
    "read_npz_fit",
    "sequences_from_npz_folder",
    "sequences_from_store",
]
