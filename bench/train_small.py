"""Bench: a short CPU training run of the motion embedding network on a small synthetic set.

Renders N synthetic pairs (default body model, a small simulated diving prior: four sub-motion spaces and
a general one), trains the network twice with the same seed and budget — with the prior (alpha heads,
L_prior) and without it (the paper's "w/o L_prior" ablation: pose parameters regressed directly) — and
prints held-out PCK@0.3/0.5 of both, the mean-pose baseline (every joint at its training-set mean
position in the crop), MPJPE, sub-motion accuracy and the time per step.

    python bench/train_small.py                    # ~8-10 min on 2 shared CPU cores
    python bench/train_small.py --n 600 --epochs 2  # a quick look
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
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1: on a shared 2-core machine 2 threads were 7x slower per step)")
    ap.add_argument("--no-augment", action="store_true")
    ap.add_argument("--work", type=Path, default=None, help="folder for the dataset and runs (default: a temp dir)")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    from body import load_body_model
    from trainer import SynthConfig, TrainConfig, make_synthetic, train, write_pairs
    from trainer.testing import make_test_space

    work = args.work or Path(tempfile.mkdtemp(prefix="sportscap-bench-"))
    space = make_test_space(name="bench-diving")
    body = load_body_model("default")
    t0 = time.perf_counter()
    data = make_synthetic(space, body, SynthConfig(n=args.n, size=args.size, seed=0, held_out=0.15))
    t_synth = time.perf_counter() - t0
    ds = write_pairs(work / "data", data).parent
    print(f"synthetic: {args.n} images {args.size}x{args.size} in {t_synth:.1f} s ({1000 * t_synth / args.n:.1f} ms/image)")

    results = {}
    for label, no_prior in (("with L_prior", False), ("without L_prior", True)):
        cfg = TrainConfig(prior="bench-diving@1.0.0", data=str(ds), out=str(work / ("run-noprior" if no_prior else "run")),
                          epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, width=args.width, hidden=256,
                          no_prior_loss=no_prior, augment=not args.no_augment, progress=False, held_out=0.15,
                          val_every=args.epochs)
        t0 = time.perf_counter()
        res = train(cfg, space=space, body_model=body)
        results[label] = (res, time.perf_counter() - t0)

    base = next(iter(results.values()))[0].baseline
    print(f"held-out frames: {base['n']}")
    print(f"{'':18s} {'PCK@0.3':>8s} {'PCK@0.5':>8s} {'MPJPE mm':>9s} {'sub-motion acc':>15s} {'s/step':>7s} {'steps':>6s} {'train s':>8s}")
    print(f"{'mean-pose baseline':18s} {base['pck@0.3']:8.3f} {base['pck@0.5']:8.3f}")
    for label, (res, secs) in results.items():
        m = res.metrics
        print(f"{label:18s} {m['pck@0.3']:8.3f} {m['pck@0.5']:8.3f} {m['mpjpe_mm']:9.1f} {m['submotion_accuracy']:15.3f} "
              f"{res.seconds_per_step:7.3f} {res.steps:6d} {secs:8.1f}")
    per = {label: {k: round(v["pck@0.5"], 3) for k, v in res.metrics["per_submotion"].items()}
           for label, (res, _) in results.items()}
    print("PCK@0.5 per sub-motion:", json.dumps(per))
    print(f"work folder: {work}")


if __name__ == "__main__":
    main()
