"""Ingest throughput: the shared C3D folder into a fresh temp store (safe reader, default limits).

    python bench/ingest.py [--dir ../shared/data/c3d] [--repeat 1]

Prints MB/s and frames/s of the first ingest (parse in the capped worker, raw bytes stored, HDF5
arrays written, catalogued) and the time of a second, idempotent pass (nothing to do).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mocap_ingest.ingest import ingest_paths  # noqa: E402
from mocap_ingest.store import Store  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", type=Path, default=REPO.parent / "shared" / "data" / "c3d")
    ap.add_argument("--repeat", type=int, default=1, help="fresh stores to time (the best is printed)")
    args = ap.parse_args(argv)
    best = None
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            with Store.open(Path(tmp) / "store") as st:
                t0 = time.perf_counter()
                rep = ingest_paths([args.dir], st)
                first = time.perf_counter() - t0
                t0 = time.perf_counter()
                again = ingest_paths([args.dir], st)
                second = time.perf_counter() - t0
                frames = sum(t.frames for r in rep.results for t in r.trials)
                files_ok = sum(r.ok for r in rep.results)
                mb = sum(Path(r.path).stat().st_size for r in rep.results if r.ok) / 1e6
                store_mb = sum(p.stat().st_size for p in (Path(tmp) / "store").rglob("*") if p.is_file()) / 1e6
                assert again.counts().get("unchanged", 0) == files_ok
        if best is None or first < best[0]:
            best = (first, second, frames, files_ok, len(rep.results), mb, store_mb)
    first, second, frames, ok, total, mb, store_mb = best
    print(f"ingest: {ok}/{total} files, {mb:.1f} MB, {frames} trial frames in {first:.2f} s: "
          f"{mb / first:.1f} MB/s, {frames / first:.0f} frames/s (store {store_mb:.1f} MB)")
    print(f"re-ingest (all unchanged): {second:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
