"""`train-synth`, `train` and `infer` on the command line: progress for the rendering, plain tables, --json."""
from __future__ import annotations

import json
import re

import cv2
import pytest

import cli


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, space):
    from body.testing import make_toy_smpl_arrays, write_smplx_npz
    from priors.artifact import write_artifact

    tmp = tmp_path_factory.mktemp("cli")
    prior = tmp / "toy-prior.h5"
    write_artifact(space.artifact, prior)
    return tmp, str(prior), str(write_smplx_npz(make_toy_smpl_arrays(), tmp / "toy.npz"))


def test_train_synth_shows_progress_and_json(inputs, capsys):
    tmp, prior, model = inputs
    args = ["train-synth", "--prior", prior, "--body-model", model, "--n", "12", "--size", "16"]
    assert cli.main(args + ["--out", str(tmp / "a")]) == 0
    out, err = capsys.readouterr()
    # not on a terminal (this test, a log): the step's line once, no bar
    assert err == f"rendering 12 synthetic pairs (16x16 px) from {space_name(prior)}\n"
    assert re.fullmatch(r"wrote 12 pairs \(16x16 px, 1 held out; sub-motions: .+\) to \S+pairs\.h5\n", out), out
    assert cli.main(args + ["--out", str(tmp / "b"), "--json"]) == 0
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert err == "" and doc["path"] == str(tmp / "b" / "pairs.h5") and doc["pairs"] == 12 and doc["size"] == 16
    assert sum(doc["submotions"].values()) == 12 and doc["held_out"] == 1


def space_name(prior: str) -> str:
    import priors

    s = priors.load(prior)
    return f"{s.name}@{s.version}"


def test_train_and_infer_print_tables_and_json(inputs, capsys):
    tmp, prior, model = inputs
    assert cli.main(["train-synth", "--prior", prior, "--body-model", model, "--n", "24", "--size", "32",
                     "--held-out", "0.25", "--out", str(tmp / "pairs")]) == 0
    capsys.readouterr()
    args = ["train", "--prior", prior, "--body-model", model, "--data", str(tmp / "pairs"), "--epochs", "1",
            "--batch-size", "6", "--width", "8"]
    assert cli.main(args + ["--out", str(tmp / "run")]) == 0
    out, err = capsys.readouterr()
    *warnings, progress = err.splitlines()
    assert progress == "training: 3 steps"  # not on a terminal: one line, not a progress bar's last frame
    assert all(w.startswith("sportscap: warning: ") for w in warnings), err  # (the toy prior names no model)
    assert "{" not in out and not re.search(r"\d\.\d{5,}", out), out  # no JSON line, no 16-digit floats
    lines = out.splitlines()
    assert lines[0].startswith(f"run {tmp / 'run'}: 3 steps, 1 epoch, ")
    head = next(i for i, line in enumerate(lines) if line.split()[:2] == ["sub-motion", "frames"])
    assert len(lines[head + 1:-1]) >= 1 and lines[-1].startswith("checkpoints in ")

    assert cli.main(args + ["--out", str(tmp / "run2"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["run"] == str(tmp / "run2") and doc["steps"] == 3 and doc["finished"] is True
    assert doc["checkpoints"]["last"] == str(tmp / "run2" / "checkpoints" / "last.pt")
    assert 0.0 <= doc["metrics"]["pck@0.5"] <= 1.0 and "pck@0.5" in doc["baseline"]

    import h5py

    frames = tmp / "frames"
    frames.mkdir()
    with h5py.File(tmp / "pairs" / "pairs.h5", "r") as f:
        for i, img in enumerate(f["images"][:3]):
            cv2.imwrite(str(frames / f"{i:02d}.png"), img[..., ::-1])
    assert cli.main(["infer", str(frames), "--run", str(tmp / "run"), "--out", str(tmp / "inf"), "--json",
                     "--no-overlay"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc == {"npz": str(tmp / "inf" / "smpl.npz"), "overlay": None, "frames": 3,
                   "submotions": doc["submotions"]} and sum(doc["submotions"].values()) == 3
