"""Benchmark of the MoSh-like fitter: accuracy on simulated sessions with ground truth, residuals on real C3D,
speed (stage 2 frames/s, ratio to 120 Hz real time, stage 1 seconds) and the stage-1 marker drift table.

    python bench/fit_accuracy.py            # everything (a few minutes on the 2-core lab machine)
    python bench/fit_accuracy.py --quick    # shorter simulated trials, real files cut to 1,200 frames
    python bench/fit_accuracy.py --solvers compiled   # one solver only (default: numpy,compiled side by side)
    python bench/fit_accuracy.py --solvers compiled --set calib_frames=48 --set pose_prior_weight=0.5,calib_iters=12
                                            # a row per set of FitConfig changes beside the defaults' row

Prints one table, a row per data set and solver (FitConfig.solver: the numpy reference and the compiled
numba one fit the same data in the same run), then per data set the compiled/numpy speed ratio and the largest
difference of the accuracy columns, the compiled solver's first-compile and cached warm-up times (fresh
processes, kept out of the per-trial figures) and the drift table. Speed is wall clock of this process; the
machine may be shared, so the CPU-time rate (process time; 2 threads may add up to 2x wall) and the load
average are printed beside it.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
SHARED = REPO.parent / "shared" / "data" / "c3d"
REAL = [SHARED / "cmu" / "135_02.c3d", SHARED / "hdm05" / "HDM_mm_01-02_03_120.c3d",
        *sorted((SHARED / "kineticstoolkit").glob("kinematics_tennis_serve*.c3d"))]


def _rows_fmt(rows, head):
    w = [max(len(str(h)), *(len(str(r[i])) for r in rows)) for i, h in enumerate(head)]
    line = "| " + " | ".join(str(h).ljust(w[i]) for i, h in enumerate(head)) + " |"
    out = [line, "|" + "|".join("-" * (x + 2) for x in w) + "|"]
    out += ["| " + " | ".join(str(r[i]).ljust(w[i]) for i in range(len(head))) + " |" for r in rows]
    return "\n".join(out)


def _fit_subject(model, trials, cfg, static=None):
    from body.markers import resolve_layout
    from fit.pipeline import calibrate_trials, fit_trial
    from fit.prior import default_pose_prior
    from body.kinematics import BodyShape

    shape = BodyShape.from_model(model, cfg.num_betas)
    prior = default_pose_prior(model.num_joints)
    spec = resolve_layout(None, model, labels=trials[0].labels)
    calib = calibrate_trials(shape, trials, spec, prior, cfg, static)
    fits, wall, cpu, frames = [], 0.0, 0.0, 0
    for t in trials:
        w0, c0 = time.perf_counter(), time.process_time()
        fits.append(fit_trial(shape, calib, t, spec, prior, cfg))
        wall += time.perf_counter() - w0
        cpu += time.process_time() - c0
        frames += t.num_frames
    return shape, calib, spec, fits, frames / wall, frames / cpu


def _all_vertices(shape, fit, frames):
    from body.kinematics import build_marker_rig
    from body.rotations import rotvec_to_rotmat

    V = shape.model.num_vertices
    ids = np.arange(V)
    rig = build_marker_rig(shape, fit.betas, ids, shape.rest_vertices(fit.betas))
    return rig.forward(rotvec_to_rotmat(fit.poses[frames]), fit.trans[frames])


def simulated(model, cfgs, quick: bool, clean: bool, seed: int, sport: str = "gymnastics", athletes: int = 1,
              trials: int = 2):
    """One row per solver (cfgs: {name: FitConfig}) on the same simulated session."""
    from simulate import FaultConfig, simulate_session

    faults = FaultConfig.clean() if clean else FaultConfig(noise_mm=2.0, gap_rate=0.10, swap_rate=0.01, ghost_rate=0.5)
    out = Path(tempfile.mkdtemp(prefix="fitbench-"))
    sim = simulate_session(out, sport, athletes=athletes, trials=1 if quick else trials, seed=seed, faults=faults,
                           marker_set="plug-in-gait-39")
    return [dict(_simulated_fit(model, cfg, sim, sport, athletes, clean), solver=name) for name, cfg in cfgs.items()]


def _simulated_fit(model, cfg, sim, sport, athletes, clean):
    from mocap_ingest.c3d_read import read_trial
    from body.kinematics import chain_transforms
    from body.rotations import rotvec_to_rotmat

    # one subject calibration per athlete, as the lab fits them
    pairs, frames_s, cpu_s, heights, stage1 = [], 0.0, 0.0, [], []  # heights: error per athlete (the worst is reported)
    for athlete in sorted({t.athlete for t in sim.trials}):
        sts = [t for t in sim.trials if t.athlete == athlete]
        shape, calib, spec, fits, fps, cpu_fps = _fit_subject(model, [read_trial(t.c3d) for t in sts], cfg,
                                                              [t.kind == "static" for t in sts])
        n = sum(f.num_frames for f in fits)
        frames_s, cpu_s = frames_s + n / fps, cpu_s + n / cpu_fps
        heights.append(abs(float(np.ptp(shape.rest_vertices(calib.betas)[:, 1])) - float(sts[0].load_truth().height_m)))
        stage1.append(calib.seconds)
        pairs += [(st, fit, shape) for st, fit in zip(sts, fits)]
    jerr, verr, swaps_hit, swaps_n, res = [], [], 0, 0, []
    for st, fit, shape in pairs:
        truth = st.load_truth()
        v = fit.frame_valid
        _, pj = chain_transforms(rotvec_to_rotmat(fit.poses[v]), model.parents, shape.rest_joints(fit.betas))
        jerr.append(np.linalg.norm(pj + fit.trans[v][:, None] - truth.joints[v], axis=-1).ravel())
        sub = np.flatnonzero(v)[::10]
        vt = _all_vertices(shape, dataclasses.replace(fit, betas=np.asarray(truth.betas)[: len(fit.betas)],
                                                      poses=truth.poses, trans=truth.trans), sub)
        vf = _all_vertices(shape, fit, sub)
        verr.append(np.linalg.norm(vf - vt, axis=-1).ravel())
        col = {l: i for i, l in enumerate(fit.marker_labels)}
        for sw in truth.swaps:
            if sw.a in col and sw.b in col:
                swaps_n += 1
                swaps_hit += bool(fit.outlier[sw.start:sw.stop, [col[sw.a], col[sw.b]]].any())
        res.append(fit.marker_residual_mm[np.isfinite(fit.marker_residual_mm)])
    frames = sum(f.num_frames for _, f, _ in pairs)
    r = np.concatenate(res)
    return {
        "data": f"sim {sport} x{athletes} {'clean' if clean else '2mm/10%gaps/1%swaps/ghosts'} ({frames} fr)",
        "joint_mm": float(np.mean(np.concatenate(jerr)) * 1000), "vertex_mm": float(np.mean(np.concatenate(verr)) * 1000),
        "height_mm": float(np.max(heights)) * 1000, "swaps": f"{swaps_hit}/{swaps_n}" if swaps_n else "-",
        "median": float(np.median(r)), "p95": float(np.percentile(r, 95)),
        "lost": sum(int((~f.frame_valid).sum()) for _, f, _ in pairs),
        "fps": frames / frames_s, "cpu_fps": frames / cpu_s, "stage1": float(np.max(stage1)), "drift": None,
    }


def real(model, cfgs, path: Path, quick: bool):
    from mocap_ingest.c3d_read import read_trials

    rows = []
    for trial, (solver, cfg) in ((t, c) for t in read_trials(path) for c in cfgs.items()):
        if quick and trial.num_frames > 1200:
            trial = dataclasses.replace(trial, markers=trial.markers[:1200], missing=trial.missing[:1200],
                                        residuals=trial.residuals[:1200], unlabeled=trial.unlabeled[:1200])
        shape, calib, spec, (fit,), fps, cpu_fps = _fit_subject(model, [trial], cfg)
        r = fit.marker_residual_mm[np.isfinite(fit.marker_residual_mm)]
        name = path.name + (f" [{trial.subject}]" if trial.subject else "")
        rows.append({
            "data": f"{name} ({trial.num_frames} fr, {spec.name})", "joint_mm": None, "vertex_mm": None,
            "height_mm": None, "swaps": "-", "median": float(np.median(r)), "p95": float(np.percentile(r, 95)),
            "lost": int(trial.num_frames - fit.frame_valid.sum()), "fps": fps, "cpu_fps": cpu_fps,
            "stage1": calib.seconds, "drift": (spec.name, dict(zip(fit.marker_labels, fit.marker_drift_mm))),
            "height_fit": fit.summary["height_m"], "solver": solver,
        })
    return rows


def compile_times() -> tuple[float, float]:
    """Seconds the compiled solver's `warm_up` takes in a fresh process with an empty numba cache (the first
    compile) and in a second fresh process that finds the first one's cache."""
    code = "from fit import warmup; print(warmup.warm_up())"
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        out = [float(subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, check=True, text=True,
                                    capture_output=True).stdout.split()[-1]) for _ in range(2)]
    return out[0], out[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip-real", action="store_true")
    ap.add_argument("--skip-sim", action="store_true")
    ap.add_argument("--sim-athletes", type=int, default=3, help="simulated athletes per sport (faulty data)")
    ap.add_argument("--solvers", default="numpy,compiled", help="FitConfig.solver values, side by side")
    ap.add_argument("--skip-compile-time", action="store_true", help="do not time the first compile")
    ap.add_argument("--set", action="append", metavar="KEY=VALUE[,KEY=VALUE]",
                    help="an extra row per use: the compiled solver with these FitConfig changes (e.g. "
                         "--set pose_prior_weight=0.5,calib_frames=48), beside the defaults")
    args = ap.parse_args()
    import logging

    logging.basicConfig(level=logging.WARNING)
    from body.loaders import load_body_arrays
    from fit import FitConfig, warmup
    from fit.config import parse_changes
    from core.errors import SportscapError

    try:  # before anything slow: a mistyped change fails at once
        cfgs = {name: FitConfig(solver=name) for name in args.solvers.split(",")}
        cfgs.update({kvs: FitConfig(**parse_changes(kvs)) for kvs in args.set or []})
    except SportscapError as exc:
        raise SystemExit(f"fit_accuracy: {exc}") from None
    compile_s = None if args.skip_compile_time else compile_times()
    warm = warmup.warm_up()  # this process: load the kernels before any timed fit
    model = load_body_arrays("default")
    rows = []
    if not args.skip_sim:
        # faulty data: several athletes of two sports, so that swaps and heights are counted over many
        rows.extend(simulated(model, cfgs, args.quick, clean=False, seed=args.seed, sport="gymnastics",
                              athletes=args.sim_athletes))
        rows.extend(simulated(model, cfgs, args.quick, clean=False, seed=args.seed, sport="diving",
                              athletes=args.sim_athletes, trials=4))
        rows.extend(simulated(model, cfgs, args.quick, clean=True, seed=args.seed + 1))
    if not args.skip_real:
        for p in REAL:
            if p.is_file():
                rows.extend(real(model, cfgs, p, args.quick))
            else:
                print(f"(missing {p}, skipped)")
    f = lambda v, d=1: "-" if v is None else (f"{v:.{d}f}" if isinstance(v, float) else str(v))  # noqa: E731
    head = ["data", "solver or change" if args.set else "solver", "joint mm", "vertex mm", "height err mm",
            "swaps flagged", "residual median mm", "residual p95 mm", "frames without fit", "stage 2 frames/s (x 120 Hz)", "cpu frames/s", "stage 1 s"]
    table = [[r["data"], r["solver"], f(r["joint_mm"]), f(r["vertex_mm"]), f(r["height_mm"]), r["swaps"],
              f(r["median"]), f(r["p95"]), r["lost"], f"{r['fps']:.0f} ({r['fps'] / 120:.1f}x)",
              f"{r['cpu_fps']:.0f}", f(r["stage1"])] for r in rows]
    print(_rows_fmt(table, head))
    print(f"load average at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if compile_s is not None:
        print(f"compiled solver warm-up, fresh processes: first compile (empty numba cache) {compile_s[0]:.1f} s, "
              f"second process (cached) {compile_s[1]:.1f} s; this process {warm:.1f} s (not in the figures above)")
    names = list(cfgs)
    if "numpy" in names and "compiled" in names:
        cols = ("joint_mm", "vertex_mm", "height_mm", "median", "p95")
        cmp = []
        for a, b in zip(*(([r for r in rows if r["solver"] == n]) for n in ("numpy", "compiled"))):
            diff = [abs(a[c] - b[c]) for c in cols if a[c] is not None]
            cmp.append([a["data"], f"{b['fps'] / a['fps']:.1f}x", f"{b['cpu_fps'] / a['cpu_fps']:.1f}x",
                        f"{a['stage1'] / b['stage1']:.1f}x", f"{max(diff):.3f}",
                        "yes" if (a["lost"], a["swaps"]) == (b["lost"], b["swaps"]) else "NO"])
        print("\ncompiled vs numpy, same run")
        print(_rows_fmt(cmp, ["data", "stage 2 speed-up (wall)", "stage 2 speed-up (cpu)", "stage 1 speed-up",
                              "largest accuracy difference mm", "frames without fit, swaps equal"]))
    # drift table: how far stage 1 moved each marker from its layout vertex (mm), per real file (one solver)
    by_layout: dict[str, list[tuple[str, dict]]] = {}
    drift_of = "compiled" if "compiled" in names else names[-1]
    for r in rows:
        if r["drift"] and r["solver"] == drift_of:
            by_layout.setdefault(r["drift"][0], []).append((r["data"].split(" (")[0], r["drift"][1]))
    for lay, items in by_layout.items():
        labels = list(items[0][1])
        print(f"\nstage-1 marker drift from layout {lay} (mm); '!' = over 30 mm in every file")
        t = []
        for l in labels:
            vals = [d.get(l, np.nan) for _, d in items]
            flag = "!" if all(v > 30 for v in vals if np.isfinite(v)) else ""
            t.append([l] + [f"{v:.0f}" for v in vals] + [flag])
        print(_rows_fmt(t, ["marker"] + [n for n, _ in items] + [""]))


if __name__ == "__main__":
    main()
