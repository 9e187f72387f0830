"""Where the fitter's diving error comes from: vertex error per sub-motion and per count of visible markers,
per-joint rotation error, and (for the entry) what the error would be with the true pose put back in for one
body part at a time.

    python bench/fit_diving_breakdown.py [--athletes 3] [--seed 0]

Same simulated data and fit as the diving row of `bench/fit_accuracy.py` (Plug-in Gait 39, 2 mm noise, 10 %
gaps, 1 % swaps, ghosts, 4 dives per athlete); vertex errors on every 10th valid frame, like that bench.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

SMOOTH_WINDOW = 15  # frames (0.125 s at 120 Hz): a zero-phase Savitzky-Golay filter of the fitted rotations

PARTS = {"root": [0], "legs": [1, 2, 4, 5, 7, 8, 10, 11], "spine/head": [3, 6, 9, 12, 15],
         "arms": [13, 14, 16, 17, 18, 19, 20, 21, 22, 23]}


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    from body.rotations import rotvec_to_rotmat

    Ra, Rb = rotvec_to_rotmat(a), rotvec_to_rotmat(b)
    c = (np.trace(np.swapaxes(Ra, -1, -2) @ Rb, axis1=-2, axis2=-1) - 1) / 2
    return np.degrees(np.arccos(np.clip(c, -1, 1)))


def _smoothed(poses: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """The fitted rotations (T, J, 3) low-passed over the valid frames: is the error jitter or bias?"""
    from scipy.signal import savgol_filter

    from body.rotations import rotmat_to_rotvec, rotvec_to_rotmat

    out = poses.copy()
    idx = np.flatnonzero(valid)
    if len(idx) > SMOOTH_WINDOW:
        R = savgol_filter(rotvec_to_rotmat(poses[idx]), SMOOTH_WINDOW, 2, axis=0, mode="interp")
        U, _, Vt = np.linalg.svd(R)          # back onto rotations
        out[idx] = rotmat_to_rotvec(U @ Vt)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--athletes", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    from fit_accuracy import _all_vertices, _fit_subject

    from body.loaders import load_body_arrays
    from mocap_ingest.c3d_read import read_trial
    from fit import FitConfig
    from simulate import FaultConfig, simulate_session

    model = load_body_arrays("default")
    cfg = FitConfig()
    faults = FaultConfig(noise_mm=2.0, gap_rate=0.10, swap_rate=0.01, ghost_rate=0.5)
    sim = simulate_session(Path(tempfile.mkdtemp(prefix="divebreak-")), "diving", athletes=args.athletes, trials=4,
                           seed=args.seed, faults=faults, marker_set="plug-in-gait-39")
    lab_l, nvis_l, ve_l, jang_l, smooth_l, part_l = [], [], [], [], [], {p: [] for p in PARTS}
    for athlete in sorted({t.athlete for t in sim.trials}):
        sts = [t for t in sim.trials if t.athlete == athlete]
        shape, _, _, fits, _, _ = _fit_subject(model, [read_trial(t.c3d) for t in sts], cfg,
                                               [t.kind == "static" for t in sts])
        for st, fit in zip(sts, fits):
            truth = st.load_truth()
            sub = np.flatnonzero(fit.frame_valid)[::10]
            true_fit = dataclasses.replace(fit, betas=np.asarray(truth.betas)[: len(fit.betas)], poses=truth.poses,
                                           trans=truth.trans)
            vt = _all_vertices(shape, true_fit, sub)

            def err(poses):
                vf = _all_vertices(shape, dataclasses.replace(fit, poses=poses), sub)
                return np.linalg.norm(vf - vt, axis=-1).mean(axis=1) * 1000

            lab = np.full(fit.num_frames, "-", dtype=object)
            for name, a, b in st.submotions:
                lab[a:b + 1] = name
            lab_l.append(lab[sub])
            nvis_l.append(np.isfinite(fit.marker_residual_mm[sub]).sum(axis=1))
            ve_l.append(err(fit.poses))
            jang_l.append(_angle_deg(truth.poses[sub], fit.poses[sub]))
            smooth_l.append(_angle_deg(truth.poses[sub], _smoothed(fit.poses, fit.frame_valid)[sub]))
            for p, js in PARTS.items():
                P = fit.poses.copy()
                P[:, js] = truth.poses[:, js]
                part_l[p].append(err(P))
    lab, nvis, ve, jang, smooth = map(np.concatenate, (lab_l, nvis_l, ve_l, jang_l, smooth_l))
    part = {p: np.concatenate(v) for p, v in part_l.items()}
    print(f"diving x{args.athletes}, seed {args.seed}: mean vertex error {ve.mean():.2f} mm over {len(ve)} frames")
    print(f"{'sub-motion':>12} {'frames':>6} {'vertex mm':>9} {'share of error':>14}")
    for m in sorted(set(lab)):
        k = lab == m
        print(f"{m:>12} {k.sum():6d} {ve[k].mean():9.2f} {ve[k].sum() / ve.sum() * 100:13.1f}%")
    print(f"{'visible':>12} {'frames':>6} {'vertex mm':>9} {'share of error':>14}")
    for lo, hi in [(3, 8), (8, 15), (15, 25), (25, 33), (33, 99)]:
        k = (nvis >= lo) & (nvis < hi)
        if k.any():
            print(f"{f'{lo}-{hi - 1}':>12} {k.sum():6d} {ve[k].mean():9.2f} {ve[k].sum() / ve.sum() * 100:13.1f}%")
    ent = lab == "entry"
    print(f"mean rotation error over joints 1-23: {jang[:, 1:].mean():.2f} deg; after a {SMOOTH_WINDOW}-frame "
          f"Savitzky-Golay low-pass of the fitted rotations: {smooth[:, 1:].mean():.2f} deg")
    print("per-joint rotation error, deg (all / entry):")
    print("  " + " ".join(f"{j}:{a:.1f}/{b:.1f}" for j, (a, b) in enumerate(zip(jang.mean(0), jang[ent].mean(0)))))
    print(f"entry vertex error {ve[ent].mean():.1f} mm; with the true pose of one part put in:")
    for p in PARTS:
        print(f"  {p:>10}: {part[p][ent].mean():6.1f} mm")


if __name__ == "__main__":
    main()
