"""Bench: a short CPU training run of the motion embedding network on a small synthetic set.

Renders N synthetic pairs (default body model, camera yaw +-90 deg, poses from four coefficient-quartile bins
of SportsCap's released diving SMES space, see trainer.testing.make_smes_space: quartiles of the first PCA
coefficient of one Gaussian, NOT sub-motions) and trains the network with the same seed and budget with the prior
(alpha heads, L_prior) and without it (the paper's "w/o L_prior" ablation: pose parameters regressed
directly), once with the paper's loss weights (L_smpl 2) and once with 2D supervision only (L_smpl 0, what
SMART-style annotations give). Prints held-out PCK@0.3/0.5 (torso-normalized), MPJPE and PA-MPJPE (mm),
the bin classifier's accuracy and seconds per step of each, and the mean-pose baseline (every joint at its
training-set mean position). Real sub-motions (simulated athletes' dives, a lab-built prior, held-out
athletes): bench/prior_value.py.

    python bench/train_small.py                     # ~5 min on 2 shared CPU cores (measured 5m11s)
    python bench/train_small.py --n 600 --epochs 2  # a quick look
    python bench/train_small.py --data DIR --seed 1 # same rendered set (DIR: <work>/data), another init

Check conclusions on a second seed: before the head-init fix in trainer/model.py every variant sat on a
seed-dependent plateau and single-seed differences of a few PCK points were noise (README, trainer
"Measured"); since, PCK@0.5 agrees across seeds 0 and 1 to 0.001.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000, help="synthetic images")
    ap.add_argument("--size", type=int, default=32, help="crop size, pixels")
    ap.add_argument("--epochs", type=int, default=12)
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--width", type=int, default=16, help="ResNet-18 stem channels")
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=0,
                    help="model-init / batch-order seed of every run (the dataset is always rendered with seed 0)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1: on a shared 2-core machine 2 threads were 7x slower per step)")
    ap.add_argument("--augment", action="store_true",
                    help="train with the paper's augmentation (off by default: this run is short)")
    ap.add_argument("--yaw", type=float, default=90.0, help="camera yaw range +-deg (180: all round, front/back ambiguous)")
    ap.add_argument("--prior-target", default="mean", choices=("mean", "gt"))
    ap.add_argument("--prior", default="smes", choices=("smes", "toy"),
                    help="smes: spaces derived from ../shared/data/smes (real diving poses); toy: simulated")
    ap.add_argument("--w-smpl", type=float, nargs="+", default=[2.0, 0.0],
                    help="L_smpl weights to run (2: the paper's; 0: 2D supervision only, as with SMART annotations)")
    ap.add_argument("--work", type=Path, default=None, help="folder for the dataset and runs (default: a temp dir)")
    ap.add_argument("--data", type=Path, default=None, help="use this rendered dataset instead of rendering one")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    from body import load_body_model
    from pairs import write_pairs
    from trainer import LossWeights, SynthConfig, TrainConfig, make_synthetic, train
    from trainer.testing import make_smes_space, make_test_space

    work = args.work or Path(tempfile.mkdtemp(prefix="sportscap-bench-"))
    smes = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "smes" / "diving_smpl_pose_pca.json"
    if args.prior == "smes" and smes.exists():
        space = make_smes_space(smes, name="bench-diving")
        print(f"prior: one space per coefficient-quartile bin of {smes.name} (SportsCap's released diving space; "
              "the bins are quartiles of its first coefficient, not sub-motions)")
    else:
        space = make_test_space(name="bench-diving")
        print("prior: simulated diving sub-motion clusters (priors.synthetic; a toy, not a lab-built prior)")
    body = load_body_model("default")
    if args.data is None:
        t0 = time.perf_counter()
        data = make_synthetic(space, body, SynthConfig(n=args.n, size=args.size, seed=0, held_out=0.15,
                                                         yaw_range=args.yaw))
        t_synth = time.perf_counter() - t0
        ds = write_pairs(work / "data", data, overwrite=True).parent  # a scratch folder of this bench
        print(f"synthetic: {args.n} images {args.size}x{args.size}, yaw +-{args.yaw:g} deg, in {t_synth:.1f} s "
              f"({1000 * t_synth / args.n:.1f} ms/image)")
    else:
        ds = args.data

    rows = []
    for w_smpl in args.w_smpl:
        for label, no_prior in (("with L_prior", False), ("without L_prior", True)):
            name = f"run-smpl{w_smpl:g}" + ("-noprior" if no_prior else "")
            cfg = TrainConfig(prior="bench-diving@1.0.0", data=str(ds), out=str(work / name), epochs=args.epochs,
                              seed=args.seed, batch_size=args.batch_size, lr=args.lr, width=args.width, hidden=256,
                              no_prior_loss=no_prior, augment=args.augment, prior_target=args.prior_target,
                              progress=False, held_out=0.15, val_every=args.epochs, weights=LossWeights(smpl=w_smpl))
            t0 = time.perf_counter()
            res = train(cfg, space=space, body_model=body)
            rows.append((f"{label}, w_smpl {w_smpl:g}", res, time.perf_counter() - t0))

    base = rows[0][1].baseline
    print(f"held-out frames: {base['n']}; metrics decode in the labelled class's space "
          "(auto: in the classifier's choice); classes: the prior's bins")
    print(f"{'':28s} {'PCK@0.3':>8s} {'PCK@0.5':>8s} {'MPJPE mm':>9s} {'PA-MPJPE':>9s} {'auto PCK@0.5':>13s} "
          f"{'class acc':>15s} {'s/step':>7s} {'steps':>6s} {'train s':>8s}")
    print(f"{'mean 2D joints baseline':28s} {base['pck@0.3']:8.3f} {base['pck@0.5']:8.3f} {base['mpjpe_mm']:9.1f} "
          f"{base['pa_mpjpe_mm']:9.1f}")
    u = base["untrained"]
    print(f"{'untrained net (mean 3D pose)':28s} {u['pck@0.3']:8.3f} {u['pck@0.5']:8.3f} {u['mpjpe_mm']:9.1f} "
          f"{u['pa_mpjpe_mm']:9.1f}")
    for label, res, secs in rows:
        m = res.metrics
        auto = m.get("auto", m)
        print(f"{label:28s} {m['pck@0.3']:8.3f} {m['pck@0.5']:8.3f} {m['mpjpe_mm']:9.1f} {m['pa_mpjpe_mm']:9.1f} "
              f"{auto['pck@0.5']:13.3f} {m['submotion_accuracy']:15.3f} {res.seconds_per_step:7.3f} {res.steps:6d} "
              f"{secs:8.1f}")
    per = {label: {k: round(v["pck@0.5"], 3) for k, v in res.metrics["per_submotion"].items()} for label, res, _ in rows}
    print("PCK@0.5 per class (bin):", json.dumps(per))
    print(f"work folder: {work}")


if __name__ == "__main__":
    main()
