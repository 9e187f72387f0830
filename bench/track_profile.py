"""Where stage 2 (fit.track.track_frames) spends its time on one real trial: compiled-kernel time against the
Python/numpy orchestration around it, per phase (key frames, fill-in levels, refine).

    python bench/track_profile.py                      # CMU 135_02, compiled solver
    python bench/track_profile.py --file hdm05/HDM_mm_01-02_03_120.c3d --repeat 3

Stage 1 runs once per file and its result is kept under the temp folder (the profile is about stage 2 only).
Prints, per phase, the wall time, the time inside the compiled calls (solve_frames, robust_cost) and the rest,
then stage 2's frames/s (wall and per CPU second) over `--repeat` runs and the load average.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
SHARED = REPO.parent / "shared" / "data" / "c3d"


def _setup(path: Path, cfg):
    """(rig, obs, vis, times, prior) of the file's first trial, stage 1 cached on disk by file and config."""
    from body.kinematics import BodyShape, build_marker_rig
    from body.loaders import load_body_arrays
    from body.markers import resolve_layout
    from fit.pipeline import calibrate_trials, trial_inputs
    from fit.prior import default_pose_prior
    from mocap_ingest.c3d_read import read_trials

    model = load_body_arrays("default")
    trial = read_trials(path)[0]
    shape = BodyShape.from_model(model, cfg.num_betas)
    prior = default_pose_prior(model.num_joints)
    spec = resolve_layout(None, model, labels=trial.labels)
    key = hashlib.sha256(f"{path}:{path.stat().st_size}:{sorted(cfg.identity().items())}".encode()).hexdigest()[:16]
    cache = Path(tempfile.gettempdir()) / f"track-profile-{key}.npz"
    if cache.is_file():
        with np.load(cache, allow_pickle=False) as d:
            betas, anchors, points = d["betas"], d["anchors"], d["points"]
    else:
        calib = calibrate_trials(shape, [trial], spec, prior, cfg)
        betas, anchors, points = calib.betas, calib.anchors, calib.points
        np.savez(cache, betas=betas, anchors=anchors, points=points)
    obs, vis = trial_inputs(trial, spec)
    rig = build_marker_rig(shape, betas, anchors, points)
    return rig, obs, vis, trial.times, prior


class _Clock:
    """Accumulates the seconds of the compiled calls, per phase of track_frames (read from the caller's frame)."""

    def __init__(self):
        self.kernel: dict[str, float] = {}
        self.calls: dict[str, int] = {}

    def wrap(self, fn, phase_of):
        def timed(*a, **k):
            ph = phase_of()
            t0 = time.perf_counter()
            out = fn(*a, **k)
            self.kernel[ph] = self.kernel.get(ph, 0.0) + time.perf_counter() - t0
            self.calls[ph] = self.calls.get(ph, 0) + 1
            return out
        return timed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--file", default="cmu/135_02.c3d", help="under ../shared/data/c3d")
    ap.add_argument("--solver", default="compiled")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cprofile", action="store_true", help="also print the top cProfile entries")
    args = ap.parse_args()
    from fit import compiled, track, warmup
    from fit.config import FitConfig

    cfg = FitConfig(solver=args.solver)
    warmup.warm_up()
    rig, obs, vis, times, prior = _setup(SHARED / args.file, cfg)
    T = len(times)
    C = cfg.chunk_frames

    def run():
        carry = None
        for s in range(0, T, C):
            e = min(T, s + C)
            tr = track.track_frames(rig, obs[s:e], vis[s:e], times[s:e], prior, cfg, carry)
            nxt = tr.carry(times[s:e])
            carry = nxt if nxt is not None else carry

    run()  # first call: packs the rig, loads anything lazily loaded
    walls, cpus = [], []
    for _ in range(args.repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        run()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    print(f"{args.file}: {T} frames, solver {args.solver}; stage 2 best of {args.repeat}: "
          f"{T / min(walls):.0f} frames/s wall, {T / min(cpus):.0f} frames/s per CPU second "
          f"(median {T / np.median(walls):.0f} wall); load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")

    # Per-phase split, instrumented run (timers add a little). Phases: what track_frames does when it calls.
    phases = _phase_split(track, compiled, run)
    print(_table(phases))
    if args.cprofile:
        import cProfile
        import pstats

        pr = cProfile.Profile()
        pr.enable()
        run()
        pr.disable()
        pstats.Stats(pr).sort_stats("tottime").print_stats(25)


def _phase_split(track, compiled, run):
    """{phase: (wall s, kernel s, calls)} of one run; the phase is the track_frames line range that calls."""
    import inspect

    if not hasattr(track, "_PHASES"):
        return None
    marks = track._PHASES  # name -> function or marker set by track, see _phase_of
    clock = _Clock()
    names = {}

    def phase_of():
        f = inspect.currentframe().f_back.f_back
        while f is not None:
            if f.f_code.co_name in marks:
                return marks[f.f_code.co_name]
            f = f.f_back
        return "other"

    saved = {n: getattr(compiled, n) for n in ("solve_frames", "robust_cost", "track_keys", "track_level")
             if hasattr(compiled, n)}
    for n, fn in saved.items():
        setattr(compiled, n, clock.wrap(fn, phase_of))
    wall: dict[str, float] = {}
    saved_t = {}
    for fname, ph in marks.items():
        fn = getattr(track, fname)
        saved_t[fname] = fn

        def timed(*a, _fn=fn, _ph=ph, **k):
            t0 = time.perf_counter()
            try:
                return _fn(*a, **k)
            finally:
                wall[_ph] = wall.get(_ph, 0.0) + time.perf_counter() - t0
        setattr(track, fname, timed)
        names[fname] = ph
    t0 = time.perf_counter()
    try:
        run()
    finally:
        total = time.perf_counter() - t0
        for n, fn in saved.items():
            setattr(compiled, n, fn)
        for n, fn in saved_t.items():
            setattr(track, n, fn)
    out = {ph: (wall.get(ph, 0.0), clock.kernel.get(ph, 0.0), clock.calls.get(ph, 0)) for ph in marks.values()}
    out["total"] = (total, sum(clock.kernel.values()), sum(clock.calls.values()))
    return out


def _table(phases) -> str:
    if phases is None:
        return "(this fit.track has no phase markers)"
    lines = ["| phase | wall s | compiled calls s | orchestration s | calls |", "|---|---|---|---|---|"]
    for ph, (w, k, c) in phases.items():
        lines.append(f"| {ph} | {w:.3f} | {k:.3f} | {w - k:.3f} | {c} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
