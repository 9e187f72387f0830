"""Time the demo's reports stage alone (3 trial reports + 1 prior report), on the demo's own inputs.

    python bench/reports_demo.py [--inputs DIR] [--repeats 3]

Builds the demo's inputs once with `pipeline.run_demo` (simulate, ingest, fit, priors; cached in --inputs,
default a folder under the system temp dir, so later runs start at once), then times
`pipeline.demo.write_demo_reports` --repeats times into a fresh folder each time. Prints wall-clock seconds
and process CPU seconds (all threads: VTK's software rasterizer is threaded) per repeat, and the median.
The CPU figure is the steadier one on a shared machine; the wall figure is what a user waits.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=Path, default=Path(tempfile.gettempdir()) / "sportscap-bench-reports-demo")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)

    import priors
    from pipeline import run_demo
    from pipeline.demo import write_demo_reports

    t = time.perf_counter()
    res = run_demo(args.inputs)  # idempotent: a second run into the same folder recomputes nothing upstream
    print(f"inputs in {args.inputs} ({time.perf_counter() - t:.1f} s to build or reuse)")
    space = priors.load(res.prior, registry=res.registry)
    walls, cpus = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            w0, c0 = time.perf_counter(), time.process_time()
            trials, prior = write_demo_reports(res.store, space, Path(tmp) / f"r{i}")
            walls.append(time.perf_counter() - w0)
            cpus.append(time.process_time() - c0)
            size = sum(f.stat().st_size for f in (Path(tmp) / f"r{i}").rglob("*") if f.is_file())
            print(f"repeat {i + 1}: {len(trials)} trial reports + 1 prior report: wall {walls[-1]:.1f} s, "
                  f"cpu {cpus[-1]:.1f} s, {size / 1e6:.1f} MB written")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"reports stage: median wall {statistics.median(walls):.1f} s, median cpu {statistics.median(cpus):.1f} s "
          f"({os.cpu_count()} cores, load average {load:.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
