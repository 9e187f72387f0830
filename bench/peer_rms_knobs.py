"""sportscap's side of bench/peer_opensim.py's RMS column under single FitConfig changes: the per-frame marker
RMS median over the markers OpenSim gets (its MAPPING), and over all layout markers, for the defaults and each
override, on the same files. No OpenSim needed: its figures are in peer_opensim.py's output (CMU 135_02
21.0 mm with its pelvis free, so x3 asks for <= 7.0 mm here).

    python bench/peer_rms_knobs.py                        # the shared tennis serve and CMU 135_02
    python bench/peer_rms_knobs.py --set robust_sigma_m=0.05 --set lost_mm=40,calib_iters=15   # two rows

Each row is one whole fit (stage 1 + stage 2) with its changes from `FitConfig()`; "spread" is the largest
minus the smallest median over the rows, per file.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from peer_opensim import FILES, map_labels, run_sportscap  # noqa: E402  (the peer bench's own pieces)

# one knob at a time, each about twice or half its default: the data term's robust scale, the priors and the
# temporal term of stage 2, stage 1's frames, shape space and placement freedom, the iterations
KNOBS = ["pose_prior_weight=0.5", "pose_prior_weight=0.25", "prior_stiff_max=1.0", "limit_weight=3.0",
         "temporal_rot_rad_s=8.0", "robust_sigma_m=0.05", "calib_frames=48", "num_betas=16", "drift_sigma_m=0.02",
         "skin_sigma_m=0.02", "chain_iters=8"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*", type=Path, help="C3D files (default: the shared tennis serve and CMU 135_02)")
    ap.add_argument("--set", action="append", metavar="KEY=VALUE[,KEY=VALUE]",
                    help=f"a row's overrides, comma-separated (default: one row each of {' '.join(KNOBS)})")
    args = ap.parse_args(argv)
    from fit import FitConfig
    from fit.config import parse_changes
    from fit.warmup import warm_up
    from mocap_ingest.c3d_read import read_trials

    warm_up()
    from core.errors import SportscapError

    try:
        rows = [("defaults", {})] + [(kvs, parse_changes(kvs)) for kvs in args.set or KNOBS]
    except SportscapError as exc:
        print(f"peer_rms_knobs: {exc}", file=sys.stderr)
        return 2
    print("| file | FitConfig change | RMS median mm, OpenSim's markers | RMS median mm, all markers | stage 1 s |")
    print("|---|---|---|---|---|")
    for path in args.files or FILES:
        trial = read_trials(path)[0]
        mapped = [a for a, _ in map_labels(trial.labels)[0]]
        medians = []
        for name, change in rows:
            run = run_sportscap(trial, FitConfig(**change), mapped)
            medians.append(float(np.nanmedian(run.rms_mapped)))
            print(f"| {path.name} | {name} | {medians[-1]:.2f} | {np.nanmedian(run.rms_all):.2f} | "
                  f"{run.stage1.wall_s:.2f} |", flush=True)
        print(f"| {path.name} | spread | {max(medians) - min(medians):.2f} | | |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
