"""Peak memory of the priors readers on hostile inputs (issue 15 items 7 and 8), through the CLI.

Each case runs `sportscap priors ...` in its own child process and prints its exit status, the first line
of its stderr and the child's peak resident memory (ru_maxrss). Cases:
- `verify` of a good artifact (the baseline: interpreter, h5py and numpy);
- `verify` of a small artifact whose /spaces/general/mean is a gzip-compressed dataset of --elements float64
  zeros (a decompression bomb: a few hundred KB on disk, elements x 8 bytes in memory);
- `import-smes` of a JSON whose `mean` is a list of --json-elements zeros;
- --flips random single-bit flips of the good artifact, each read by `read_artifact` in a forked child:
  how many end in a SportscapError (one line), read cleanly, raise anything else (a traceback), or kill the
  child by a signal (the HDF5 library crashing; the CLI reads user-named files in a worker for that).
Run: python bench/priors_hostile.py [--elements 100000000] [--json-elements 20000000] [--flips 800]
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
_CHILD = ("import resource, subprocess, sys; p = subprocess.run(sys.argv[1:], capture_output=True, text=True); "
          "print(p.returncode); print((p.stderr.strip().splitlines() or [''])[0][:200]); "
          "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")


def peak(args: list[str]) -> tuple[int, str, float]:
    """(exit status, first stderr line, peak RSS in MB) of `sportscap ARGS` in a fresh process."""
    out = subprocess.run([sys.executable, "-c", _CHILD, sys.executable, "-m", "cli", *args],
                         capture_output=True, text=True, cwd=REPO, check=True).stdout.splitlines()
    return int(out[0]), out[1], int(out[2]) / 1024.0


def good_artifact(path: Path) -> Path:
    import numpy as np

    from priors.artifact import PriorArtifact, Subspace, write_artifact
    from priors.pca import prior_weights

    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(69, 5)))
    ev = np.array([5.0, 4.0, 3.0, 2.0, 1.0])
    sp = Subspace("general", rng.normal(size=69), np.ascontiguousarray(q.T), ev, prior_weights(ev))
    write_artifact(PriorArtifact("bench", "1.0.0", "smpl_body", "rad", {"general": sp}), path)
    return path


def bomb_artifact(good: Path, path: Path, elements: int) -> Path:
    import shutil

    import h5py
    import numpy as np

    shutil.copy(good, path)
    chunk = min(1 << 20, elements)
    with h5py.File(path, "r+") as f:
        g = f["spaces/general"]
        del g["mean"]
        ds = g.create_dataset("mean", shape=(elements,), dtype="f8", chunks=(chunk,), compression="gzip",
                              compression_opts=9, shuffle=True)
        zeros = np.zeros(chunk)
        for i in range(0, elements, chunk):
            n = min(chunk, elements - i)
            ds[i:i + n] = zeros[:n]
    return path


def flip_outcomes(good: Path, n: int, seed: int = 0) -> dict[str, int]:
    """Counts of what `read_artifact` does with `n` single-bit flips of `good` (each in a forked child)."""
    import collections
    import os

    import numpy as np

    from core.errors import SportscapError
    from priors.artifact import read_artifact

    raw = good.read_bytes()
    rng = np.random.default_rng(seed)
    counts: collections.Counter = collections.Counter()
    path = good.with_name("flipped.h5")
    for _ in range(n):
        data = bytearray(raw)
        data[int(rng.integers(0, len(raw)))] ^= 1 << int(rng.integers(0, 8))
        path.write_bytes(bytes(data))
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(r)
            try:
                read_artifact(path)
                msg = "read cleanly"
            except SportscapError:
                msg = "one-line error"
            except BaseException as exc:  # noqa: BLE001 - counted
                msg = f"traceback ({type(exc).__name__})"
            os.write(w, msg.encode())
            os._exit(0)
        os.close(w)
        with os.fdopen(r, "rb") as fh:
            msg = fh.read().decode()
        _, status = os.waitpid(pid, 0)
        counts[msg if not os.WIFSIGNALED(status) else f"killed by signal {os.WTERMSIG(status)}"] += 1
    return dict(sorted(counts.items()))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--elements", type=int, default=100_000_000)
    ap.add_argument("--json-elements", type=int, default=20_000_000)
    ap.add_argument("--flips", type=int, default=800)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        good = good_artifact(tmp / "good.h5")
        bomb = bomb_artifact(good, tmp / "bomb.h5", args.elements)
        big = tmp / "big.json"
        with open(big, "w") as fh:
            fh.write('{"mean": [' + ",".join(["0"] * args.json_elements) + '], "basis": [], "eigenv": []}')
        cases = [
            (f"verify good artifact ({good.stat().st_size / 1e3:.0f} KB)", ["priors", "verify", str(good)]),
            (f"verify bomb: {args.elements:.0e} compressed elements ({bomb.stat().st_size / 1e3:.0f} KB)",
             ["priors", "verify", str(bomb)]),
            (f"import-smes: {args.json_elements:.0e}-element list ({big.stat().st_size / 1e6:.0f} MB)",
             ["priors", "import-smes", str(big), "--name", "big", "--version", "1.0.0",
              "--registry", str(tmp / "reg")]),
        ]
        for label, cli_args in cases:
            code, err, mb = peak(cli_args)
            print(f"{label:<62} exit {code}  peak RSS {mb:7.0f} MB  | {err}")
        if args.flips:
            print(f"{args.flips} single-bit flips of the good artifact, read_artifact: {flip_outcomes(good, args.flips)}")


if __name__ == "__main__":
    main()
