"""Benchmark BodyModel: forward and forward+backward, full mesh vs a 50-vertex subset, B = 1, 64, 512.

    python bench/body_forward.py [--body-model default|PATH|toy] [--threads 2] [--repeats 5]

float32, torch.set_num_threads(--threads). Uses the built-in default model when it is installed, else a
SMPL-sized toy mesh (body.testing, 6,776 vertices, 10 betas, pose blend shapes) and says so. Prints a
table of median times (ms) and the subset speed-up at B = 512.
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from body.loaders import DEFAULT_MODEL_PATH, load_body_arrays
from body.model import BodyModel
from body.testing import make_toy_smpl_arrays


def median_ms(fn, repeats: int) -> float:
    fn()                                             # warm-up (allocations, lazy init)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--body-model", default="default", help="'default', a model path, or 'toy'")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    if args.body_model == "toy" or (args.body_model == "default" and not DEFAULT_MODEL_PATH.is_file()):
        arrays = make_toy_smpl_arrays(num_betas=10, rings=11, around=22)
        what = "SMPL-sized toy model (body.testing; the default model is not installed)"
    else:
        arrays = load_body_arrays(args.body_model)
        what = f"{arrays.model_id} ({args.body_model})"
    model = BodyModel(arrays, dtype=torch.float32)
    ids = np.random.default_rng(0).choice(arrays.num_vertices, size=50, replace=False)
    sub = model.subset(ids)
    print(f"model: {what}: {arrays.num_vertices} vertices, {arrays.num_joints} joints, {arrays.num_betas} betas, "
          f"pose blend shapes: {'yes' if arrays.posedirs is not None else 'no'}")
    print(f"float32, torch {torch.__version__}, threads={args.threads}, median of {args.repeats}")
    print(f"{'B':>5} {'path':>7} {'forward ms':>11} {'fwd+bwd ms':>11}")
    results = {}
    for B in (1, 64, 512):
        g = torch.Generator().manual_seed(B)
        poses = 0.3 * torch.randn(B, arrays.num_joints, 3, generator=g)
        betas = torch.randn(B, arrays.num_betas, generator=g)
        trans = torch.randn(B, 3, generator=g)
        for name, m in (("full", model), ("subset", sub)):
            def fwd():
                with torch.no_grad():
                    m(poses, betas, trans)

            def fwd_bwd():
                p, b, t = (x.clone().requires_grad_() for x in (poses, betas, trans))
                out = m(p, b, t)
                (out.vertices.square().sum() + out.joints.square().sum()).backward()

            f, fb = median_ms(fwd, args.repeats), median_ms(fwd_bwd, args.repeats)
            results[(B, name)] = (f, fb)
            print(f"{B:>5} {name:>7} {f:>11.2f} {fb:>11.2f}")
    (ff, ffb), (sf, sfb) = results[(512, "full")], results[(512, "subset")]
    print(f"subset (50 vertices) speed-up at B=512: forward {ff / sf:.1f}x, forward+backward {ffb / sfb:.1f}x")


if __name__ == "__main__":
    main()
