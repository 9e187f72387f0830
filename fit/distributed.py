"""Fit many stored trials on a Dask cluster: stage 1 per body, then stage 2 per trial in chunks, on workers
that never touch the store; only this process (the client) writes to it.

The work is the single-process `fit_store`'s, cut into tasks:
  stage1-<calibration key>            one body's calibration (`calibrate_trials`)
  chunk-<trial key>-<c>               chunk c of a trial (`track_frames`); it starts from the previous chunk's
                                      `Carry`, so a trial's chunks run one after another, exactly as
                                      `fit_trial` joins them (trials run side by side)
  fit-<trial key>                     the trial's `Fit` assembled from its chunks by `fit_trial` itself
The keys are content hashes (the calibration key holds the trials' sha256 and revisions, the body model
digest, the layout digest, the fit config identity and the fitter version; the trial key adds the trial's
sha256 and revision), and the client keeps the single-process resume state under STORE/fitwork/: each
calibration and each chunk is saved as it arrives, each finished fit goes into the store at once
(`Store.add_fit`, atomic). So a re-run skips stored fits, reuses saved calibrations and chunks, and a
Ctrl-C leaves nothing half-written. Fit ids are the single-process ones (the same config record), and the
arrays are bitwise equal (the numpy fitter is deterministic across processes, tests/fit/test_determinism.py).

A worker that dies mid-task: the scheduler runs its tasks again on another worker (Dask gives up on a task
after `distributed.scheduler.allowed-failures` deaths, 3 by default); the client asks the scheduler which
tasks it ran again (`TaskState.suspicious`) and reports each. The cluster plumbing (connecting, collecting,
Ctrl-C, the rerun report) is `core.cluster`'s, shared with `mocap_ingest.distributed`. A task that fails (bad input) fails only its trial (or its body's
trials, for stage 1): the others go on, and the failure is reported with the trial id.
"""
from __future__ import annotations

import dataclasses
import hashlib
import logging
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from body.kinematics import BodyShape, build_marker_rig
from body.markers import MarkerLayout
from core.cluster import TaskPool, check_workers, failure_reason, own_client
from core.errors import UserInputError
from fit.config import FitConfig
from fit.pipeline import (FitOutcome, _load_chunk, _save_chunk, calibrate_trials, fit_trial, plan_store_fits,
                          read_calibration, target_records, trial_inputs, write_calibration)
from fit.prior import PosePrior, default_pose_prior
from fit.track import Carry, TrackResult, track_frames

__all__ = ["ClusterReport", "fit_cluster"]

log = logging.getLogger(__name__)


@dataclass
class ClusterReport:
    """What a cluster run did. outcomes: one per trial asked for (store order); retried: 'KEY (trial): worker
    ADDRESS died' for each task the scheduler had to run again; failed: trial_id -> one-line reason."""

    outcomes: list[FitOutcome] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    retried: list[str] = field(default_factory=list)
    tasks: dict[str, int] = field(default_factory=lambda: {"stage1": 0, "chunks": 0, "chunks_resumed": 0,
                                                           "calibrations_reused": 0, "fits": 0})
    workers: int = 0
    scheduler: str = ""


# ---------------------------------------------------------------- the tasks (run on workers)
def _given(value):
    return value


def _stage1(shape: BodyShape, trials: list, spec: MarkerLayout, prior: PosePrior, cfg: FitConfig,
            static: list[bool]):
    return calibrate_trials(shape, trials, spec, prior, cfg, static)


def _chunk(shape: BodyShape, calib, trial, spec: MarkerLayout, prior: PosePrior, cfg: FitConfig, s: int, e: int,
           carry_in) -> tuple[TrackResult, Carry | None, float]:
    """Chunk [s, e) of `trial`: what `fit_trial`'s loop computes for it, with the carry it passes on.
    carry_in: a Carry (or None), or the previous chunk's result, whose carry it is."""
    t0 = time.perf_counter()
    if isinstance(carry_in, tuple):
        carry_in = carry_in[1]
    obs, vis = trial_inputs(trial, spec)
    rig = build_marker_rig(shape, calib.betas, calib.anchors, calib.points)
    tr = track_frames(rig, obs[s:e], vis[s:e], trial.times[s:e], prior, cfg, carry_in)
    nxt = tr.carry(trial.times[s:e])
    return tr, (nxt if nxt is not None else carry_in), time.perf_counter() - t0


def _assemble(shape: BodyShape, calib, trial, spec: MarkerLayout, prior: PosePrior, cfg: FitConfig,
              chunks: list, meta: dict):
    """The trial's Fit from its chunks, by `fit_trial` itself (it finds every chunk on disk and only joins)."""
    with tempfile.TemporaryDirectory(prefix="sportscap-fit-") as tmp:
        for c, ch in enumerate(chunks):
            _save_chunk(Path(tmp) / f"chunk-{c:05d}.npz", ch[0] if isinstance(ch, tuple) else ch)
        fit = fit_trial(shape, calib, trial, spec, prior, cfg, trial_id=meta["trial_id"], work_dir=Path(tmp),
                        layout_source=meta["layout_source"], config_record=meta["config_record"])
    summary = {**fit.summary, "calibration_group": list(meta["group"]), "calibration_notes": list(meta["notes"])}
    seconds = sum(ch[2] for ch in chunks if isinstance(ch, tuple))  # the chunks computed in this run
    computed = sum(len(ch[0].valid) for ch in chunks if isinstance(ch, tuple))
    summary["stage2_seconds"] = round(seconds, 3)  # fit_trial only joined: the figures of the chunk tasks
    summary["stage2_frames_per_s"] = round(computed / seconds, 1) if computed and seconds > 0 else None
    return dataclasses.replace(fit, summary=summary)


# ---------------------------------------------------------------- the client
def _trial_key(chash: str, rec) -> str:
    return hashlib.sha256(f"{chash}\0{rec.trial_id}\0{rec.sha256}@{rec.revision}".encode()).hexdigest()[:20]


def fit_cluster(
    store_dir: str | Path | None,
    targets: Sequence[str] = (),
    *,
    all_trials: bool = False,
    body_model: str = "default",
    layout: MarkerLayout | str | Path | None = None,
    cfg: FitConfig | None = None,
    prior: PosePrior | None = None,
    model=None,
    workers: int | None = None,
    scheduler: str | None = None,
    client=None,
    progress: Callable[[int, int], None] | None = None,
    on_saved: Callable[[str, str], None] | None = None,
) -> ClusterReport:
    """Fit the trials/sessions `targets` (or, with `all_trials`, every trial of the store) on a Dask
    cluster: `client` (an existing distributed.Client), else `scheduler` (tcp://HOST:8786), else a
    LocalCluster of `workers` processes. progress(done, total) counts tasks; on_saved(kind, key) is called
    after each thing the client writes (kind: calibration | chunk | fit)."""
    from mocap_ingest.store import Store

    cfg = cfg or FitConfig()
    if model is None:
        from body.loaders import load_body_arrays
        model = load_body_arrays(body_model)
    shape = BodyShape.from_model(model, cfg.num_betas)
    prior = prior or default_pose_prior(model.num_joints)
    if not targets and not all_trials:
        raise UserInputError("name trials or sessions to fit, or give --all")
    if client is None and scheduler is None:
        check_workers(workers)  # before any work
    report = ClusterReport()
    with Store.open(store_dir, create=False) as store:
        if all_trials:
            records = store.trials()
        else:
            seen, records = set(), []
            for t in targets:
                for r in target_records(store, t):
                    if r.trial_id not in seen:
                        seen.add(r.trial_id)
                        records.append(r)
        order = {r.trial_id: i for i, r in enumerate(records)}
        plans = plan_store_fits(store, records, model=model, body_model=body_model, layout=layout, cfg=cfg,
                                prior=prior)
        todo_plans = []
        for plan in plans:
            chash = store.config_hash(plan.record)
            todo = []
            for r in plan.asked:
                existing = store.find_fit(r.trial_id, chash)
                if existing:
                    report.outcomes.append(FitOutcome(r.trial_id, existing, "unchanged", r.frames, 0.0, None,
                                                      store.fit(existing).summary, plan.group, plan.notes))
                else:
                    todo.append(r)
            if todo:
                todo_plans.append((plan, chash, todo))
        if todo_plans:
            with own_client(client, workers, scheduler) as c:
                _run(c, store, todo_plans, shape, prior, cfg, model.digest, report, progress, on_saved)
    report.outcomes.sort(key=lambda o: order.get(o.trial_id, len(order)))
    return report


@dataclass
class _TrialWork:
    plan: Any
    chash: str
    rec: Any
    wdir: Path
    chunks: list          # per chunk: TrackResult (resumed from disk) or (TrackResult, Carry, seconds)
    t0: float


def _run(client, store, todo_plans, shape, prior, cfg, digest, report: ClusterReport, progress, on_saved) -> None:
    work = store.root / "fitwork"
    work.mkdir(parents=True, exist_ok=True)
    report.workers = len(client.scheduler_info().get("workers", {}))
    report.scheduler = str(client.scheduler_info().get("address", ""))
    with TaskPool(client) as pool:  # Ctrl-C: what was saved stays; the rest is cancelled and the next run resumes
        _submit_all(pool, work, todo_plans, shape, prior, cfg, digest, report)
        if progress is not None:
            progress(0, pool.total)
        for f, what in pool.finished():  # a trial's chunks are collected (saved) before its fit
            _collect(f, what, store, digest, report, on_saved)
            if progress is not None:
                progress(pool.done, pool.total)
        report.retried = pool.reruns(_describe)
    for line in report.retried:
        log.warning(line)


def _submit_all(pool: TaskPool, work: Path, todo_plans, shape, prior, cfg, digest, report: ClusterReport) -> None:
    # inputs go in as tasks that return them, not `scatter`: the scheduler can recompute a task's result when
    # the worker holding it dies, but scattered data lost with its worker cancels everything that needs it
    shape_f = pool.submit(_given, shape, key=f"body-{digest[:20]}", collect=False)
    prior_f = pool.submit(_given, prior, key=f"prior-{hashlib.sha256(prior.name.encode()).hexdigest()[:20]}",
                          collect=False)

    def submit(fn, *args, key: str, kind: str, what):
        return pool.submit(fn, *args, key=key, meaning=(kind, what))

    for plan, chash, todo in todo_plans:
        cpath = work / f"calib-{plan.calib_key}.h5"
        calib = read_calibration(cpath) if cpath.is_file() else None
        needed = plan.body if calib is None else todo  # workers get only the trials their tasks read
        trial_f = {r.trial_id: pool.submit(_given, plan.trials[r.trial_id], key=f"trial-{r.sha256[:20]}-{r.revision}",
                                           collect=False) for r in needed}
        if calib is None:
            calib = submit(_stage1, shape_f, [trial_f[r.trial_id] for r in plan.body], plan.spec, prior_f, cfg,
                           [r.kind == "static" for r in plan.body], key=f"stage1-{plan.calib_key}", kind="stage1",
                           what=(cpath, [r.trial_id for r in todo]))
        else:
            report.tasks["calibrations_reused"] += 1
        for r in todo:
            tkey = _trial_key(chash, r)
            wdir = work / f"{r.trial_id}-{chash[:16]}"   # the single-process path's resume folder
            wdir.mkdir(parents=True, exist_ok=True)
            tw = _TrialWork(plan, chash, r, wdir, [], time.perf_counter())
            T, C = plan.trials[r.trial_id].num_frames, cfg.chunk_frames
            times = plan.trials[r.trial_id].times
            carry, upstream = None, None
            for c, s in enumerate(range(0, T, C)):
                e = min(T, s + C)
                tr = _load_chunk(wdir / f"chunk-{c:05d}.npz") if upstream is None else None
                if tr is not None and len(tr.valid) == e - s:  # a saved prefix: resumed, as fit_trial would
                    tw.chunks.append(tr)
                    nxt = tr.carry(times[s:e])
                    carry = nxt if nxt is not None else carry
                    report.tasks["chunks_resumed"] += 1
                    continue
                prev = upstream if upstream is not None else carry
                upstream = submit(_chunk, shape_f, calib, trial_f[r.trial_id], plan.spec, prior_f, cfg, s, e, prev,
                                  key=f"chunk-{tkey}-{c:05d}", kind="chunk", what=(tw, c))
                tw.chunks.append(upstream)
            meta = {"trial_id": r.trial_id, "layout_source": plan.layout_source, "group": plan.group,
                    "notes": plan.notes,
                    "config_record": {**plan.record, "fit_config": cfg.to_dict(), "layout_source": plan.layout_source}}
            submit(_assemble, shape_f, calib, trial_f[r.trial_id], plan.spec, prior_f, cfg, list(tw.chunks), meta,
                   key=f"fit-{tkey}", kind="fit", what=tw)


def _describe(key: str, meaning: tuple[str, Any]) -> str:
    """The trial(s) a task is for, for the rerun report."""
    kind, what = meaning
    return what[0].rec.trial_id if kind == "chunk" else what.rec.trial_id if kind == "fit" else ", ".join(what[1])


def _collect(f, meaning: tuple[str, Any], store, digest, report: ClusterReport, on_saved) -> None:
    """Save what finished task `f` computed (the client is the only writer)."""
    from fit.fit_io import write_fit

    kind, what = meaning
    if f.status != "finished":
        trials = what[1] if kind == "stage1" else [(what[0] if kind == "chunk" else what).rec.trial_id]
        reason = failure_reason(f)
        for tid in trials:
            report.failed.setdefault(tid, f"{f.key}: {reason}")
        return
    result = f.result()
    if kind == "stage1":
        write_calibration(what[0], result)
        report.tasks["stage1"] += 1
        if on_saved:
            on_saved("calibration", f.key)
    elif kind == "chunk":
        tw, c = what
        _save_chunk(tw.wdir / f"chunk-{c:05d}.npz", result[0])
        report.tasks["chunks"] += 1
        if on_saved:
            on_saved("chunk", f.key)
    else:
        tw = what
        fit = result
        out = tw.wdir / "fit.h5"
        write_fit(out, fit)
        fit_id = store.add_fit(tw.rec.trial_id, out, tw.plan.record, fit.summary, digest)
        shutil.rmtree(tw.wdir, ignore_errors=True)
        dt = time.perf_counter() - tw.t0
        report.tasks["fits"] += 1
        report.outcomes.append(FitOutcome(tw.rec.trial_id, fit_id, "fitted", fit.num_frames, dt,
                                          fit.num_frames / dt if dt > 0 else None, fit.summary, tw.plan.group,
                                          tw.plan.notes))
        if on_saved:
            on_saved("fit", f.key)
