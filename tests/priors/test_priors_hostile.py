"""Hostile and damaged artifact files (issue 15.8): links, unknown members, oversized declarations, flipped
bits. Each is refused in one line naming the file, by the library and by `priors verify` / `priors show`,
and nothing is read before the declared shapes are checked."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

import cli
from priors.artifact import PriorArtifact, Subspace, read_artifact, write_artifact
from priors.errors import ArtifactFormatError
from priors.pca import prior_weights

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def good(tmp_path) -> Path:
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(69, 5)))
    ev = np.array([5.0, 4.0, 3.0, 2.0, 1.0])
    sp = Subspace("general", rng.normal(size=69), np.ascontiguousarray(q.T), ev, prior_weights(ev))
    path = tmp_path / "good.h5"
    write_artifact(PriorArtifact("hostile", "1.0.0", "smpl_body", "rad", {"general": sp}), path)
    return path


def _edit(good: Path, name: str, edit) -> Path:
    path = good.with_name(name)
    shutil.copy(good, path)
    with h5py.File(path, "r+", libver=getattr(edit, "libver", None)) as f:
        edit(f)
    return path


def _replace(f, where: str, **kw) -> None:
    del f[where]
    f.create_dataset(where, **kw)


def _bomb(f, elements: int = 20_000_000) -> None:
    """/spaces/general/mean becomes `elements` gzip-compressed zeros: < 1 MB on disk, 160 MB as float64."""
    del f["spaces/general/mean"]
    ds = f.create_dataset("spaces/general/mean", shape=(elements,), dtype="f8", chunks=(1 << 20,),
                          compression="gzip", compression_opts=1)
    zeros = np.zeros(1 << 20)
    for i in range(0, elements, 1 << 20):
        n = min(1 << 20, elements - i)
        ds[i:i + n] = zeros[:n]


def _huge_attribute(f) -> None:
    """A 1.6 MB attribute (dense attribute storage needs a new-style object header, hence libver latest)."""
    del f["provenance/notes"]
    f.create_dataset("provenance/notes", data="notes", dtype=h5py.string_dtype())
    f["provenance/notes"].attrs["padding"] = np.zeros(200_000)


_huge_attribute.libver = "latest"


def _external_target(f) -> None:
    target = Path(f.filename).with_name("elsewhere.h5")
    with h5py.File(target, "w") as other:
        other["secret"] = np.arange(3.0)
    f["spaces/general/extra"] = h5py.ExternalLink(str(target), "/secret")


HOSTILE = {
    "soft-link-loop": (lambda f: f.__setitem__("loop", h5py.SoftLink("/loop")), "/loop is a soft link"),
    "soft-link-for-a-dataset": (lambda f: (f.__delitem__("spaces/general/mean"),
                                           f.__setitem__("spaces/general/mean", h5py.SoftLink("/spaces/general/components"))),
                                "/spaces/general/mean is a soft link"),
    "external-link-missing": (lambda f: f.__setitem__("spaces/general/extra", h5py.ExternalLink("/nonexistent.h5", "/")),
                              "external link .*never read other files"),
    "external-link-existing": (_external_target, "/spaces/general/extra is an external link"),
    "hard-link-cycle": (lambda f: f.__setitem__("spaces/general/up", f["/"]), "/spaces/general/up is not part of"),
    "unknown-dataset": (lambda f: f.create_dataset("junk", data=np.zeros(3)), "/junk is not part of the artifact"),
    "compressed-bomb": (_bomb, r"/spaces/general/mean declares shape \(20000000,\); the schema expects \(D,\) = \(69,\)"),
    "unwritten-huge-dataset": (lambda f: _replace(f, "spaces/general/components", shape=(5, 10**9), dtype="f8"),
                               r"components declares shape \(5, 1000000000\)"),
    "k-above-d": (lambda f: _replace(f, "spaces/general/components", data=np.zeros((70, 69))),
                  "K = 70 lies outside 1..69"),
    "string-mean": (lambda f: _replace(f, "spaces/general/mean", data=np.array([b"x"] * 69)),
                    "mean has type |S1; the schema stores float64"),
    "group-for-a-dataset": (lambda f: (f.__delitem__("spaces/general/eigenvalues"),
                                       f.create_group("spaces/general/eigenvalues")), "is a group; the schema has a dataset"),
    "huge-attribute": (_huge_attribute, r"attribute 'padding' of /provenance/notes declares \(200000,\) x float64"),
    "huge-dim": (lambda f: f.attrs.__setitem__("dim", 10**9), "dim = 1000000000 lies outside"),
    "spaces-not-a-list": (lambda f: f.attrs.__setitem__("spaces", "[" * 100_000), "spaces is not a JSON list"),
    "text-as-array": (lambda f: _replace(f, "provenance/notes", data=np.zeros(3)), "/provenance/notes declares"),
}


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_hostile_artifact_is_refused_in_one_line(good, case):
    edit, message = HOSTILE[case]
    path = _edit(good, f"{case}.h5", edit)
    with pytest.raises(ArtifactFormatError, match=message) as err:
        read_artifact(path)
    assert str(err.value).startswith(str(path)) and "\n" not in str(err.value)


@pytest.mark.parametrize("case", ["soft-link-loop", "external-link-missing", "hard-link-cycle", "compressed-bomb"])
def test_verify_and_show_refuse_hostile_files_in_one_line(good, case, capsys):
    path = _edit(good, f"{case}.h5", HOSTILE[case][0])
    for args in (["priors", "verify", str(path)], ["priors", "show", str(path)]):
        code = cli.main(args)
        out = capsys.readouterr()
        assert code == 1 and out.out == "", args
        assert len(out.err.strip().splitlines()) == 1 and str(path) in out.err, out.err


def _peak_rss_mb(args: list[str]) -> float:
    """Peak resident memory (MB) of `sportscap ARGS` and its children, measured in a fresh process."""
    child = ("import resource, subprocess, sys; subprocess.run(sys.argv[1:], capture_output=True); "
             "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
    out = subprocess.run([sys.executable, "-c", child, sys.executable, "-m", "cli", *args], cwd=REPO,
                         capture_output=True, text=True, check=True).stdout
    return int(out.split()[-1]) / 1024.0


def test_compressed_bomb_is_refused_before_its_data_is_read(good):
    """160 MB of declared float64 in a < 1 MB file: verify must not read it (was: read, then digest mismatch)."""
    bomb = _edit(good, "bomb.h5", _bomb)
    assert bomb.stat().st_size < 2_000_000
    baseline = _peak_rss_mb(["priors", "verify", str(good)])
    hostile = _peak_rss_mb(["priors", "verify", str(bomb)])
    assert hostile < baseline + 50, (baseline, hostile)


_FLIPS = """
import json, os, sys
import numpy as np
from core.errors import SportscapError
from priors.artifact import read_artifact

good, n = sys.argv[1], int(sys.argv[2])
raw = open(good, "rb").read()
rng = np.random.default_rng(15)
path = good + ".flipped.h5"
tracebacks = []
for i in range(n):
    pos, bit = int(rng.integers(0, len(raw))), int(rng.integers(0, 8))
    data = bytearray(raw)
    data[pos] ^= 1 << bit
    open(path, "wb").write(bytes(data))
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        try:
            read_artifact(path)
            msg = ""
        except SportscapError:
            msg = ""
        except BaseException as exc:
            msg = f"{pos}/{bit}: {type(exc).__name__}: {exc}"[:200]
        os.write(w, msg.encode())
        os._exit(0)
    os.close(w)
    with os.fdopen(r, "rb") as fh:
        msg = fh.read().decode()
    os.waitpid(pid, 0)
    if msg:
        tracebacks.append(msg)
print(json.dumps(tracebacks))
"""


def test_flipped_bits_never_give_a_traceback(good):
    """200 single-bit flips of an artifact, each read in a forked child (of a small process, so forks are
    cheap): every failure is a SportscapError. The HDF5 library itself segfaults on a few flips; those children
    die by a signal, which the CLI's worker turns into one line (test_worker_turns_a_crash_into_one_line)."""
    import json

    out = subprocess.run([sys.executable, "-c", _FLIPS, str(good), "200"], capture_output=True, text=True,
                         cwd=REPO, check=True).stdout
    assert json.loads(out.strip().splitlines()[-1]) == []


def test_worker_turns_a_crash_into_one_line(good, capsys, monkeypatch):
    crash = good.with_name("segv-me.h5")
    shutil.copy(good, crash)
    monkeypatch.setenv("SPORTSCAP_PRIOR_WORKER_FAULT", "segv-me")
    code = cli.main(["priors", "verify", str(crash)])
    err = capsys.readouterr().err
    assert code == 1 and "HDF5 library crashed reading it (SIGSEGV)" in err and str(crash) in err
    assert len(err.strip().splitlines()) == 1
    assert cli.main(["priors", "verify", str(good)]) == 0  # other files unaffected
