"""Stage 1 (subject calibration) on real C3D files, as bench/peer_opensim.py and bench/fit_accuracy.py run it:
body model load, layout, then `fit.pipeline.calibrate_trials` (rig build, quick track, frame selection,
Gauss-Newton iterations). Wall and process CPU seconds per subject, with the load average, and where the CPU
seconds go (cProfile with a CPU clock, cumulative seconds of the stage's parts).

    python bench/fit_stage1.py                          # the shared tennis serve and CMU 135_02
    python bench/fit_stage1.py FILE.c3d --repeat 5      # other files, more repeats (the minimum is reported)
    python bench/fit_stage1.py --solver numpy           # the numpy reference

The compiled kernels are loaded (or compiled) before the clock starts; that warm-up is printed beside.
Runs from any checkout of the project (a tree without fit.compiled_calibrate is timed as it is).
"""
from __future__ import annotations

import argparse
import cProfile
import logging
import os
import pstats
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
SHARED = REPO.parent / "shared" / "data" / "c3d"
FILES = [SHARED / "kineticstoolkit" / "kinematics_tennis_serve.c3d", SHARED / "cmu" / "135_02.c3d"]

# (label, module file suffix, function name): the parts of stage 1 whose cumulative CPU seconds are shown.
# Parts nest (the quick track is inside calibrate_subject); names missing from a tree are left out.
PARTS = [
    ("stage 1 in all (calibrate_trials)", "fit/pipeline.py", "calibrate_trials"),
    ("quick track (template body)", "fit/track.py", "track_frames"),
    ("  its cold starts", "fit/track.py", "cold"),
    ("frame selection", "fit/calibrate.py", "_select_frames"),
    ("rig builds", "body/kinematics.py", "build_marker_rig"),
    ("vertex normals", "body/kinematics.py", "vertex_normals"),
    ("vertex normals (compiled)", "fit/compiled_calibrate.py", "vertex_normals"),
    ("GN system, numpy reference (assemble + central differences)", "fit/calibrate.py", "reference_system"),
    ("  assemble (frame blocks)", "fit/solver.py", "assemble"),
    ("  marker forward passes", "fit/track.py", "markers"),
    ("  geometry (rest marker positions)", "fit/calibrate.py", "geometry"),
    ("GN system, compiled", "fit/compiled_calibrate.py", "system"),
    ("Schur step, compiled (Cholesky)", "fit/compiled_calibrate.py", "schur_step"),
    ("dense solves (np.linalg.solve)", "numpy/linalg/_linalg.py", "solve"),
    ("step cost (total)", "fit/calibrate.py", "total"),
]


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def run_stage1(model_ref, trial, cfg):
    from body.kinematics import BodyShape
    from body.loaders import load_body_arrays
    from body.markers import resolve_layout
    from fit.pipeline import calibrate_trials
    from fit.prior import default_pose_prior

    model = load_body_arrays(model_ref)
    shape = BodyShape.from_model(model, cfg.num_betas)
    prior = default_pose_prior(model.num_joints)
    spec = resolve_layout(None, model, labels=trial.labels)
    return calibrate_trials(shape, [trial], spec, prior, cfg)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*", type=Path)
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per file (the minimum is reported)")
    ap.add_argument("--solver", default=None, help="FitConfig.solver (default: the library's default)")
    ap.add_argument("--no-profile", action="store_true", help="skip the per-part CPU breakdown")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    from fit import FitConfig
    from mocap_ingest.c3d_read import read_trials

    warm = []
    for mod in ("warmup", "compiled", "compiled_calibrate"):  # the first this tree has (trees before fit.warmup)
        try:
            m = __import__(f"fit.{mod}", fromlist=["warm_up"])
        except ImportError:
            continue
        warm.append(f"fit.{mod} {m.warm_up():.1f} s")
        if mod == "warmup":
            break
    cfg = FitConfig() if args.solver is None else FitConfig(solver=args.solver)
    print(f"tree {REPO}; solver {getattr(cfg, 'solver', 'numpy')}; kernels ready: {', '.join(warm) or '-'}; "
          f"{os.cpu_count()} cpus, load {_load()}")
    for path in args.files or FILES:
        trial = read_trials(path)[0]
        run_stage1("default", trial, cfg)  # first call: file caches, lazy imports
        walls, cpus = [], []
        for _ in range(args.repeat):
            w0, c0 = time.perf_counter(), time.process_time()
            calib = run_stage1("default", trial, cfg)
            walls.append(time.perf_counter() - w0)
            cpus.append(time.process_time() - c0)
        print(f"\n{path.name} ({trial.num_frames} frames, {len(trial.labels)} markers): stage 1 incl. model load "
              f"min {min(walls):.3f} s wall, {min(cpus):.3f} s cpu (of {args.repeat}: wall "
              f"{' '.join(f'{w:.3f}' for w in walls)}; cpu {' '.join(f'{c:.3f}' for c in cpus)}); "
              f"residual median {calib.residual_mm:.4f} mm, {len(calib.frames)} frames; load {_load()}")
        if args.no_profile:
            continue
        prof = cProfile.Profile(time.process_time)
        c0 = time.process_time()
        prof.runcall(run_stage1, "default", trial, cfg)
        total = time.process_time() - c0
        st = pstats.Stats(prof).stats
        print(f"  CPU seconds by part (one profiled run, {total:.3f} s cpu with the profiler's overhead):")
        for label, file, fn in PARTS:
            hits = [(v[1], v[3]) for (f, _, name), v in st.items() if name == fn and f.endswith(file)]
            if hits:
                print(f"    {label:62s} {sum(c for _, c in hits):7.3f} s  ({sum(n for n, _ in hits)} calls)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
