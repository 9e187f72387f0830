"""Fuzz the safe C3D reader with mutated real files; prints outcomes, the worst time and memory per case.

    python bench/fuzz_c3d.py --cases 2000            # the full run quoted in the README
    python bench/fuzz_c3d.py --cases 50 --budget-s 60

Mutations (picked at random per case): bit flips (mostly in the header and parameter section, where
ezc3d is fragile), truncations, header field corruption (parameter block, point count, frame range,
data start, scale, rate; parameter type/dimension bytes) and splices (a chunk of another file or of
random bytes written over or inserted). Every case goes through `SafeReader.parse` and then the
in-process interpretation `trials_from_parsed`, exactly as `sportscap ingest` does.

"Crashed the parent" counts cases where this process got anything but a `SportscapError` (a Python
exception escaping the reader); a segfault in this process would end the run before the summary, so
a printed summary with 0 there means the parent survived every case.
"""
from __future__ import annotations

import argparse
import collections
import resource
import struct
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from core.errors import SportscapError  # noqa: E402
from mocap_ingest.c3d_read import trials_from_parsed  # noqa: E402
from mocap_ingest.safe_read import SafeReader  # noqa: E402

DEFAULT_DIR = REPO.parent / "shared" / "data" / "c3d"


def _flip(data: bytearray, rng: np.random.Generator) -> str:
    n = int(rng.integers(1, 9))
    hot = min(len(data), 4096)
    for _ in range(n):
        pos = int(rng.integers(0, hot)) if rng.random() < 0.8 else int(rng.integers(0, len(data)))
        data[pos] ^= 1 << int(rng.integers(0, 8))
    return f"flip x{n}"


def _truncate(data: bytearray, rng: np.random.Generator) -> str:
    keep = int(rng.integers(0, len(data)))
    del data[keep:]
    return "truncate"


_HEADER_FIELDS = {"param_block": (0, "B"), "points": (2, "<H"), "analog": (4, "<H"), "first": (6, "<H"),
                  "last": (8, "<H"), "gap": (10, "<H"), "scale": (12, "<f"), "data_start": (16, "<H"),
                  "rate": (20, "<f")}


def _header(data: bytearray, rng: np.random.Generator) -> str:
    name = str(rng.choice(list(_HEADER_FIELDS) + ["param_type", "param_dims"]))
    if name in _HEADER_FIELDS:
        off, fmt = _HEADER_FIELDS[name]
        if fmt == "<f":
            val = float(rng.choice([0.0, -0.0, 1e30, -1e30, float("nan"), float("inf"), -1.0, 1e-30]))
        else:
            top = 255 if fmt == "B" else 65535
            val = int(rng.choice([0, 1, 2, top, top - 1, int(rng.integers(0, top + 1))]))
        if len(data) >= off + struct.calcsize(fmt):
            struct.pack_into(fmt, data, off, val)
        return f"header {name}"
    # the parameter section: hit a type or dimension byte of some parameter
    pb = data[0] if data else 0
    start = max(pb - 1, 0) * 512 + 4
    if start + 64 < len(data):
        pos = start + int(rng.integers(0, min(4096, len(data) - start)))
        data[pos] = int(rng.choice([0, 1, 2, 4, 127, 128, 255, int(rng.integers(0, 256))]))
    return f"header {name}"


def _splice(data: bytearray, rng: np.random.Generator, donors: list[bytes]) -> str:
    n = int(rng.integers(1, 4096))
    chunk = rng.bytes(n) if rng.random() < 0.5 else (lambda d: d[int(rng.integers(0, max(len(d) - n, 1))):][:n])(
        donors[int(rng.integers(0, len(donors)))])
    pos = int(rng.integers(0, len(data)))
    if rng.random() < 0.5:
        data[pos:pos] = chunk
        return "splice insert"
    data[pos:pos + len(chunk)] = chunk
    return "splice overwrite"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dir", type=Path, default=DEFAULT_DIR, help="folder of real C3D files to mutate")
    ap.add_argument("--timeout", type=float, default=10.0, help="per-case parser timeout, s")
    ap.add_argument("--memory-mb", type=int, default=2048, help="parser memory cap, MB")
    ap.add_argument("--budget-s", type=float, default=None, help="stop after this many seconds")
    ap.add_argument("--max-size-mb", type=float, default=2.5, help="skip source files larger than this (speed)")
    args = ap.parse_args(argv)

    files = sorted(p for p in args.dir.rglob("*.c3d") if p.stat().st_size <= args.max_size_mb * 1e6)
    if not files:
        print(f"no C3D files under {args.dir}", file=sys.stderr)
        return 2
    donors = [p.read_bytes() for p in files]
    rng = np.random.default_rng(args.seed)
    outcomes: collections.Counter[str] = collections.Counter()
    reasons: collections.Counter[str] = collections.Counter()
    parent_failures: list[str] = []
    worst_t, worst_t_case, worst_mem, worst_mem_case = 0.0, "", 0.0, ""
    t_start = time.perf_counter()
    done = 0
    with tempfile.TemporaryDirectory() as tmp, SafeReader(timeout_s=args.timeout, memory_mb=args.memory_mb) as reader:
        case_path = Path(tmp) / "case.c3d"
        for i in range(args.cases):
            if args.budget_s is not None and time.perf_counter() - t_start > args.budget_s:
                break
            k = int(rng.integers(0, len(files)))
            data = bytearray(donors[k])
            kind = rng.choice(["flip", "truncate", "header", "splice"], p=[0.4, 0.15, 0.3, 0.15])
            what = {"flip": _flip, "truncate": _truncate, "header": _header}.get(kind)
            desc = what(data, rng) if what else _splice(data, rng, donors)
            case_path.write_bytes(bytes(data))
            label = f"#{i} {files[k].name} {desc}"
            t0 = time.perf_counter()
            try:
                trials_from_parsed(reader.parse(case_path), case_path)
                outcomes["accepted"] += 1
            except SportscapError as exc:
                outcomes["refused"] += 1
                msg = exc.message
                reasons[msg.split(":")[0].split("(")[0].strip()[:40]] += 1
            except Exception as exc:  # anything else escaped to the parent: a bug to fix
                parent_failures.append(f"{label}: {type(exc).__name__}: {exc}")
            dt = time.perf_counter() - t0
            if dt > worst_t:
                worst_t, worst_t_case = dt, label
            if reader.last_peak_rss_mb > worst_mem:
                worst_mem, worst_mem_case = reader.last_peak_rss_mb, label
            done += 1
    wall = time.perf_counter() - t_start
    parent_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(f"fuzz_c3d: {done} cases from {len(files)} files in {wall:.0f} s (seed {args.seed}, "
          f"timeout {args.timeout:g} s, memory cap {args.memory_mb} MB)")
    print(f"  crashed the parent: {len(parent_failures)}")
    print(f"  refused: {outcomes['refused']}   accepted: {outcomes['accepted']}   worker restarts "
          f"(crash/timeout/memory, contained): {reader.restarts}")
    print(f"  worst time per case: {worst_t:.2f} s ({worst_t_case})")
    print(f"  worst parser memory (peak RSS of the worker): {worst_mem:.0f} MB ({worst_mem_case})")
    print(f"  parent peak RSS: {parent_rss:.0f} MB")
    print("  refusal reasons: " + ", ".join(f"{r} x{n}" for r, n in reasons.most_common(12)))
    for line in parent_failures[:20]:
        print("  PARENT FAILURE " + line)
    return 1 if parent_failures else 0


if __name__ == "__main__":
    sys.exit(main())
