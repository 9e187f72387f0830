"""`run_demo`: the whole pipeline on built-in simulated data, each stage through its public API.

Every stage is the same call a user's command makes (`sportscap simulate session`, `ingest`, `fit`,
`priors build`, `report trial`, `report prior`), so the demo doubles as a walk-through; each is idempotent,
so running the demo twice into one folder recomputes nothing.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from core.errors import SportscapError

log = logging.getLogger(__name__)

Say = Callable[[str], None]


class DemoError(SportscapError):
    """A demo stage produced nothing usable."""


@dataclass(frozen=True)
class DemoResult:
    out_dir: Path
    session_dirs: tuple[Path, ...]
    store: Path
    registry: Path
    prior: str                       # name@version
    prior_path: Path
    trial_reports: tuple[Path, ...]  # index.html of each trial report
    prior_report: Path
    timings_s: dict[str, float] = field(default_factory=dict)
    headline: dict = field(default_factory=dict)


def run_demo(out_dir: str | Path, *, athletes: int = 3, dives: int = 4, seed: int = 0, name: str = "diving",
             version: str = "0.1.0", report_trials: int = 1, video_frames: int = 48,
             say: Say = lambda s: None) -> DemoResult:
    """Simulate a diving session (athletes x (static + dives); 4 dives cover the 5132D twist dive), ingest, fit,
    build + publish
    `name@version` into OUT/registry, render reports under OUT/reports. Returns paths, timings, headline numbers.

    report_trials: how many dives per athlete get a trial report (each renders images and a short video).
    """
    from fit import fit_store
    from mocap_ingest.ingest import ingest_paths
    from simulate.session import simulate_session
    from mocap_ingest.store import Store
    import priors
    from priors.actions import build
    from priors.evaluate import held_out_names

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()

    sim_dir = out / "session"
    say(f"[1/5] simulate: {athletes} athletes x (static + {dives} dives) -> {sim_dir}")
    if (sim_dir / "simulation.json").exists():
        session_dirs = tuple(sorted(p.parent for p in sim_dir.glob("*/session.toml")))
        say("      already simulated (reusing it)")
    else:
        sim = simulate_session(sim_dir, sport="diving", athletes=athletes, trials=dives, seed=seed)
        session_dirs = sim.session_dirs
        say(f"      {len(sim.trials)} trials, {sim.num_frames} frames")
    timings["simulate"] = time.perf_counter() - t0

    t = time.perf_counter()
    store_dir = out / "store"
    say(f"[2/5] ingest -> {store_dir}")
    with Store.open(store_dir, create=True) as store:
        rep = ingest_paths(session_dirs, store)
        session_ids = sorted({r.session_id for r in store.trials()})
    counts = rep.counts()
    say("      " + ", ".join(f"{n} {k}" for k, n in counts.items()))
    if not rep.ok:
        raise DemoError(f"{len(rep.failed)} simulated files failed to ingest: {rep.failed[0].error}")
    timings["ingest"] = time.perf_counter() - t

    t = time.perf_counter()
    say(f"[3/5] fit {len(session_ids)} sessions (stage 1 per athlete, stage 2 per frame)")
    outcomes = []
    for sid in session_ids:
        outcomes += fit_store(store_dir, sid)
    frames = sum(o.frames for o in outcomes)
    fitted = [o for o in outcomes if o.status == "fitted"]
    medians = [o.summary.get("residual_median_mm") for o in outcomes if o.summary.get("residual_median_mm") is not None]
    p95s = [o.summary.get("residual_p95_mm") for o in outcomes if o.summary.get("residual_p95_mm") is not None]
    say(f"      {len(outcomes)} trials, {frames} frames ({len(fitted)} fitted, {len(outcomes) - len(fitted)} unchanged)")
    timings["fit"] = time.perf_counter() - t

    t = time.perf_counter()
    registry = out / "registry"
    spec = f"{name}@{version}"
    say(f"[4/5] build + publish {spec} -> {registry}")
    from priors.errors import PublishConflictError

    try:
        built = build(sport="diving", name=name, version=version, store=store_dir, registry=registry)
    except PublishConflictError:
        raise DemoError(f"{registry} already holds {spec} built from other fits (an older code version?); "
                        "published priors are immutable", path=out,
                        hint=f"remove {out} or run the demo with another --out") from None
    space = priors.load(spec, registry=registry)
    ks = {m: space.num_components(m) for m in space.spaces}
    say("      " + ", ".join(f"{m}: K={k}" for m, k in ks.items()) + f" ({built.status})")
    timings["priors"] = time.perf_counter() - t

    t = time.perf_counter()
    reports_dir = out / "reports"
    say(f"[5/5] reports -> {reports_dir}")
    trial_reports, prior_rep = write_demo_reports(store_dir, space, reports_dir, report_trials=report_trials,
                                                  video_frames=video_frames)
    timings["reports"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0

    summary = (space.evaluation or {}).get("summary", {})
    headline = {
        "trials": len(outcomes), "frames_fitted": frames,
        # per sub-motion: K of its own space for the general space's held-out error at the general K
        "k_for_general_error": {m: (summary[m].get("k_bin_for_same_error"), summary[m].get("k_general"))
                                for m in space.submotions if m in summary},
        "held_out": held_out_names(space.evaluation or {}),
        "residual_median_mm": float(sum(medians) / len(medians)) if medians else None,
        "residual_p95_mm": float(max(p95s)) if p95s else None,
        "components": ks, "prior_status": built.status, "prior_digest": space.digest,
    }
    return DemoResult(out_dir=out, session_dirs=tuple(session_dirs), store=store_dir, registry=registry, prior=spec,
                      prior_path=Path(built.path), trial_reports=tuple(trial_reports), prior_report=prior_rep.html,
                      timings_s=timings, headline=headline)


def write_demo_reports(store_dir: Path, space, reports_dir: Path, *, report_trials: int = 1,
                       video_frames: int = 48) -> tuple[list[Path], object]:
    """The demo's reports stage: a trial report for the first `report_trials` dives of each session, and the
    prior report of `space`. Returns (trial report pages, PriorReport)."""
    from body.loaders import load_body_arrays
    from body.model import BodyModel
    from body.render import OffscreenRenderer
    from fit import read_fit
    from mocap_ingest.store import Store
    from reports.prior_report import write_prior_report
    from reports.trial_report import write_trial_report

    arrays = load_body_arrays("default")
    trial_reports = []
    # one VTK scene for every report: starting one costs about a second
    with OffscreenRenderer(arrays.faces) as renderer, Store.open(store_dir, create=False) as store:
        fits = sorted(store.fits(), key=lambda r: r.trial_id)
        per_session: dict[str, int] = {}
        for rec in fits:
            trial = store.trial(rec.trial_id)
            if "static" in trial.name.lower() or per_session.get(rec.session_id, 0) >= report_trials:
                continue
            per_session[rec.session_id] = per_session.get(rec.session_id, 0) + 1
            fit = read_fit(store.fit_path(rec.fit_id))
            folder = reports_dir / "trials" / rec.trial_id.replace("/", "__")
            r = write_trial_report(fit, store.load_trial(rec.trial_id), arrays, folder, video_frames=video_frames,
                                   renderer=renderer)
            trial_reports.append(r.html)
        prior_rep = write_prior_report(space, reports_dir / "prior" / f"{space.name}-{space.version}",
                                       BodyModel(arrays), renderer=renderer)
    return trial_reports, prior_rep
