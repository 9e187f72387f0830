"""Time the demo's fit stage (`sportscap demo`: 3 diving athletes, 4,640 frames) in a fresh folder.

    python bench/fit_demo.py

Runs `pipeline.run_demo` into a new temp folder (simulate, ingest, fit, priors, reports) and prints each
stage's wall seconds (the fit stage is stage 1 for every athlete plus stage 2 for every frame), the process CPU
seconds and the load average. The demo fits with the library's default solver; its kernels are loaded (or
compiled) before the clock starts, so the figure is the per-run cost; the warm-up is printed beside it.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.parse_args(argv)
    try:
        from fit import warmup
        print(f"compiled kernels ready in {warmup.warm_up():.1f} s (disk cache or first compile)")
    except ImportError:  # a tree without the compiled solver (the before figure)
        pass
    from pipeline import run_demo

    with tempfile.TemporaryDirectory() as tmp:
        c0 = time.process_time()
        res = run_demo(Path(tmp) / "demo")
        cpu = time.process_time() - c0
    t = res.timings_s
    print(f"frames fitted {res.headline['frames_fitted']}; " + ", ".join(f"{k} {v:.1f} s" for k, v in t.items())
          + f"; process cpu {cpu:.1f} s; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
