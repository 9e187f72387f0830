"""How far the fitter's stage 1 (subject calibration) slides each layout marker on real C3D files.

A layout vertex that drifts several centimetres the same way in every file is misplaced; this is the check
the marker rules in body/markers/rules.py were tuned with. Dev tool (uses mocap_ingest's fitter), e.g.

    python scripts/check_layout_drift.py ../shared/data/c3d/cmu/135_02.c3d ../shared/data/c3d/pycgm/Static_trial.c3d

prints the calibration residual per file, then per marker: files, median |drift| and the mean drift vector
(cm, body frame: x = left, y = up, z = forward) with its spread.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("c3d", nargs="+", type=Path)
    ap.add_argument("--body-model", default="default")
    ap.add_argument("--layout", default=None, help="layout name or file (default: the best match per file)")
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    import body
    from body.markers import best_layout_for, resolve_layout
    from mocap_ingest.c3d_read import read_trials
    from body.kinematics import BodyShape
    from fit.config import FitConfig
    from fit.pipeline import calibrate_trials
    from fit.prior import default_pose_prior

    model = body.load_body_arrays(args.body_model)
    cfg = FitConfig()
    shape = BodyShape.from_model(model, cfg.num_betas)
    prior = default_pose_prior(model.num_joints)
    rows: dict[str, list[np.ndarray]] = {}
    for path in args.c3d:
        trial = read_trials(path, safe=False)[0]
        layout = args.layout or best_layout_for(trial.labels)[0]
        spec = resolve_layout(layout, model)
        calib = calibrate_trials(shape, [trial], spec, prior, cfg)
        normals = shape.vertex_normals(calib.betas)
        placed = shape.rest_vertices(calib.betas, spec.vertex_ids) + spec.offsets_m[:, None] * normals[spec.vertex_ids]
        drift = calib.points - placed
        present = set(trial.labels)
        for i, label in enumerate(spec.labels):
            if label in present:
                rows.setdefault(label, []).append(drift[i] * 100)
        print(f"{path.name}: layout {spec.name}, residual {calib.residual_mm:.2f} mm, "
              f"median drift {np.median(calib.drift_m) * 100:.1f} cm", flush=True)
    print("label  files  median|drift| cm  mean drift (x, y, z) cm  sd")
    for label, vs in sorted(rows.items(), key=lambda kv: -np.median(np.linalg.norm(kv[1], axis=1))):
        v = np.array(vs)
        print(f"{label:6s} {len(v):5d}  {np.median(np.linalg.norm(v, axis=1)):15.1f}  "
              f"{np.array2string(v.mean(0), precision=1):>22s}  {np.array2string(v.std(0), precision=1)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
