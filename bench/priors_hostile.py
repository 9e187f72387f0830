"""Peak memory of the priors readers on hostile inputs (issue 15 items 7 and 8), through the CLI.

Each case runs `sportscap priors ...` in its own child process and prints its exit status, the first line
of its stderr and the child's peak resident memory (ru_maxrss). Cases:
- `verify` of a good artifact (the baseline: interpreter, h5py and numpy);
- `verify` of a small artifact whose /spaces/general/mean is a gzip-compressed dataset of --elements float64
  zeros (a decompression bomb: a few hundred KB on disk, elements x 8 bytes in memory);
- `import-smes` of a JSON whose `mean` is a list of --json-elements zeros.
Run: python bench/priors_hostile.py [--elements 100000000] [--json-elements 20000000]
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
    chunk = 1 << 20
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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--elements", type=int, default=100_000_000)
    ap.add_argument("--json-elements", type=int, default=20_000_000)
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


if __name__ == "__main__":
    main()
