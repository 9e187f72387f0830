"""Compare two checkouts of the fitter: one solver iteration's cost, and digests of what the fitter produces.

    python bench/fit_kernels.py                         # this checkout
    python /path/to/other/checkout/bench/fit_kernels.py # the other one, then compare the lines

- "iteration": `fit.compiled.solve_frames` on 250 frames of the shared tennis serve (its own calibration, a cold
  root from `rigid_init_batch`, 25 iterations), one thread, microseconds per frame and iteration, the minimum
  of `--repeat` runs (the machine's noise only ever adds).
- "digest": SHA-256 (first 12 hex digits) of stage 1's output (betas, marker points, anchors, skin heights,
  drifts) and stage 2's (poses, trans, residuals) on the NaN serve, the 2-player serve's first athlete and CMU
  135_02, default FitConfig. Equal digests on two checkouts: the same fits to the bit, so a speed change there
  changed no result.
Runs from any checkout that has `fit.compiled` (it imports the tree it lives in, not an installed copy).
"""
from __future__ import annotations

import argparse
import hashlib
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
SHARED = REPO.parent / "shared" / "data" / "c3d"
DIGEST_FILES = ["kineticstoolkit/kinematics_tennis_serve_nan.c3d", "kineticstoolkit/kinematics_tennis_serve_2players.c3d",
                "cmu/135_02.c3d"]
TIMING_FILE = "kineticstoolkit/kinematics_tennis_serve.c3d"


def _digest(*arrays) -> str:
    import numpy as np

    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:12]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15, help="timed runs of the iteration figure (minimum kept)")
    ap.add_argument("--shared", type=Path, default=SHARED, help=f"the shared C3D folder (default {SHARED})")
    args = ap.parse_args(argv)
    import numpy as np

    import fit
    from body.kinematics import BodyShape, build_marker_rig
    from body.loaders import load_body_arrays
    from body.markers import resolve_layout
    from fit import FitConfig, compiled, warmup
    from fit.pipeline import calibrate_trials, fit_trial, trial_inputs
    from fit.prior import default_pose_prior
    from fit.track import rigid_init_batch
    from mocap_ingest.c3d_read import read_trials

    missing = [f for f in [TIMING_FILE, *DIGEST_FILES] if not (args.shared / f).is_file()]
    if missing:
        print(f"fit_kernels: missing {', '.join(str(args.shared / f) for f in missing)}", file=sys.stderr)
        return 2
    warm = warmup.warm_up()
    print(f"tree {Path(fit.__file__).parent.parent}; kernels ready in {warm:.1f} s; {os.cpu_count()} cpus; "
          f"load {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    model = load_body_arrays("default")
    cfg = FitConfig()
    shape = BodyShape.from_model(model, cfg.num_betas)
    prior = default_pose_prior(model.num_joints)

    trial = read_trials(args.shared / TIMING_FILE)[0]
    spec = resolve_layout(None, model, labels=trial.labels)
    calib = calibrate_trials(shape, [trial], spec, prior, cfg)
    rig = build_marker_rig(shape, calib.betas, calib.anchors, calib.points)
    obs, vis = trial_inputs(trial, spec)
    idx = np.arange(0, min(len(obs), 1000), 4)
    o, v = np.where(vis[idx][..., None], obs[idx], 0.0), vis[idx]
    hR, hT = rigid_init_batch(rig, o, v)
    R0 = np.broadcast_to(np.eye(3), (len(idx), model.num_joints, 3, 3)).copy()
    R0[:, 0] = hR[:, 0]
    threads = compiled.set_threads(1)
    iters, best = 25, float("inf")
    for _ in range(max(1, args.repeat)):
        t0 = time.perf_counter()
        compiled.solve_frames(rig, R0, hT[:, 0], o, v, prior, cfg, iters)
        best = min(best, time.perf_counter() - t0)
    compiled.set_threads(os.cpu_count() or 1)
    print(f"iteration: {best / (len(idx) * iters) * 1e6:.2f} us per frame and iteration ({TIMING_FILE}, {len(idx)} "
          f"frames x {iters} iterations, {threads} thread, min of {args.repeat})")

    for name in DIGEST_FILES:
        trial = read_trials(args.shared / name)[0]
        spec = resolve_layout(None, model, labels=trial.labels)
        c = calibrate_trials(shape, [trial], spec, prior, cfg)
        f = fit_trial(shape, c, trial, spec, prior, cfg)
        print(f"digest: {name} stage 1 {_digest(c.betas, c.points, c.anchors, c.skin_m, c.drift_m)} "
              f"stage 2 {_digest(f.poses, f.trans, f.marker_residual_mm)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
