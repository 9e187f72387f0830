"""`sportscap train-synth` never replaces a dataset silently: refused unless --overwrite, before any rendering."""
from __future__ import annotations

import hashlib

import pytest

import cli
from pairs.format import read_pairs, write_pairs


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def inputs(tmp_path, space):
    from body.testing import make_toy_smpl_arrays, write_smplx_npz
    from priors.artifact import write_artifact

    prior = tmp_path / "toy-prior.h5"
    write_artifact(space.artifact, prior)
    return str(prior), str(write_smplx_npz(make_toy_smpl_arrays(), tmp_path / "toy.npz"))


def test_train_synth_twice_refuses_unless_overwrite(inputs, tmp_path, capsys):
    prior, model = inputs
    out = tmp_path / "synth"
    args = ["train-synth", "--prior", prior, "--body-model", model, "--out", str(out), "--n", "8", "--size", "16"]
    assert cli.main(args) == 0
    first = _sha(out / "pairs.h5")
    capsys.readouterr()
    assert cli.main(args + ["--seed", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pairs.h5" in err and "already exists" in err and "--overwrite" in err
    assert _sha(out / "pairs.h5") == first and sorted(p.name for p in out.iterdir()) == ["pairs.h5"]
    assert cli.main(args + ["--seed", "1", "--overwrite"]) == 0
    assert _sha(out / "pairs.h5") != first and len(read_pairs(out)) == 8


def test_write_pairs_keeps_an_existing_dataset_unless_told(tiny_data, tmp_path):
    from core.errors import UserInputError

    path = write_pairs(tmp_path, tiny_data)
    before = _sha(path)
    with pytest.raises(UserInputError, match="already exists"):
        write_pairs(tmp_path, tiny_data)
    assert _sha(path) == before and sorted(p.name for p in tmp_path.iterdir()) == ["pairs.h5"]
    write_pairs(tmp_path, tiny_data, overwrite=True)
