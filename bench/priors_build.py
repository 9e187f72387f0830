"""Benchmark of the prior build: 1M frames of 72-D poses (streaming PCA and a full build), and load time.

Prints wall time and peak resident memory (ru_maxrss) of each step. Targets (issue 6): a 1M-frame x 72-D
build in <= 30 s and <= 2 GB; `priors.load` in <= 50 ms.
Run: python bench/priors_build.py [--frames 1000000]
"""
from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=1_000_000)
    args = ap.parse_args()

    import numpy as np

    from priors import load
    from priors.artifact import write_artifact
    from priors.build import BuildConfig, build_prior
    from priors.pca import StreamingPCA
    from priors.synthetic import make_synthetic_sequences
    from priors.taxonomy import load_taxonomy

    per_seg = 1000
    trials = max(1, args.frames // (10 * 4 * per_seg))
    t0 = time.perf_counter()
    seqs = make_synthetic_sequences(n_athletes=10, trials_per_athlete=trials, frames_per_segment=per_seg, seed=0)
    n = sum(s.num_frames for s in seqs)
    import os

    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} (shared with other jobs)")
    print(f"data: {n} frames x 72-D in {len(seqs)} trials, made in {time.perf_counter() - t0:.1f} s; "
          f"peak RSS {rss_mb():.0f} MB")

    t0 = time.perf_counter()
    res = build_prior(seqs, load_taxonomy("diving"), BuildConfig("bench", "1.0.0", representation="smpl_full"))
    build_s = time.perf_counter() - t0
    ks = {m: s.num_components for m, s in res.artifact.spaces.items()}
    print(f"build_prior smpl_full (72-D, 4 bins + general, continuity fix, held-out evaluation): {build_s:.1f} s; "
          f"peak RSS {rss_mb():.0f} MB; K {ks}")

    X = np.concatenate([s.poses.reshape(s.num_frames, 72) for s in seqs])  # +576 MB for this step only
    t0 = time.perf_counter()
    pca = StreamingPCA(variance=0.95).fit(X)
    print(f"StreamingPCA.fit on {X.shape[0]} x {X.shape[1]} float64: {time.perf_counter() - t0:.2f} s "
          f"(K={pca.n_components_}); peak RSS {rss_mb():.0f} MB")
    del X

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.h5"
        write_artifact(res.artifact, path)
        times = []
        for _ in range(20):
            t0 = time.perf_counter()
            load(path)
            times.append(time.perf_counter() - t0)
        print(f"priors.load (warm, digest verified): median {1000 * statistics.median(times):.1f} ms, "
              f"max {1000 * max(times):.1f} ms over 20 loads ({path.stat().st_size // 1024} KB file)")
        cold = subprocess.run([sys.executable, "-c", "import time; t=time.perf_counter(); import priors; "
                               f"priors.load({str(path)!r}); print(time.perf_counter()-t)"],
                              capture_output=True, text=True, check=True)
        print(f"priors.load in a fresh interpreter (import priors + h5py included): "
              f"{1000 * float(cold.stdout.strip()):.0f} ms")


if __name__ == "__main__":
    main()
