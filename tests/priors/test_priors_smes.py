"""SMES v1.0 interop: import -> artifact file -> export reproduces the released files byte for byte."""
from __future__ import annotations

import numpy as np
import pytest

import priors
from priors.artifact import write_artifact
from priors.errors import ArtifactFormatError, PriorError
from priors.registry import Registry
from priors.smes import read_smes, smes_text, write_smes

FILES = ["diving_smpl_pose_pca.json", "boxing_smpl_pose_pca.json", "gym_2d_pose_pca.json"]


@pytest.mark.parametrize("name", FILES)
def test_round_trip_is_byte_identical(smes_dir, tmp_path, name):
    src = smes_dir / name
    art = read_smes(src, name="x", version="1.0.0")
    write_artifact(art, tmp_path / "x.h5")
    back = priors.load(tmp_path / "x.h5").artifact
    assert back.spaces["general"].eigenvalue_kind == "scatter" and back.origin == "smes-import"
    out = write_smes(back, tmp_path / name)
    assert out.read_bytes() == src.read_bytes()


def test_diving_decodes_to_valid_poses(smes_dir):
    space = priors.load(smes_dir / "diving_smpl_pose_pca.json")
    assert space.digest.startswith("sha256:") and priors.load(smes_dir / "diving_smpl_pose_pca.json").digest == space.digest
    assert space.representation == "smpl_body" and space.dim == 69 and space.submotions == ()
    K = space.num_components("general")
    rng = np.random.default_rng(0)
    alpha = rng.uniform(-1, 1, (100, K))
    theta = space.decode(alpha, "general")
    assert theta.shape == (100, 69) and np.all(np.isfinite(theta))
    angles = np.linalg.norm(theta.reshape(100, 23, 3), axis=-1)
    assert angles.max() < 2 * np.pi
    np.testing.assert_allclose(space.encode(theta, "general"), alpha, atol=1e-9)
    w = space.prior_weights("general")
    assert np.all(np.diff(w) >= -1e-12) and np.isclose(w.mean(), 1.0)
    with pytest.raises(PriorError, match="unnormalized scatter"):
        space.sample("general", 3)


def test_import_via_registry_and_bad_files(smes_dir, tmp_path):
    from priors.actions import export_smes, import_smes

    rec, path, status, assumed = import_smes(smes_dir / FILES[0], name="diving-smes", version="1.0.0",
                                             registry=tmp_path)
    assert status == "published" and "scatter" in assumed
    assert import_smes(smes_dir / FILES[0], name="diving-smes", version="1.0.0", registry=tmp_path)[2] == "unchanged"
    out = export_smes("diving-smes@latest", tmp_path / "o.json", registry=tmp_path)
    assert out.read_bytes() == (smes_dir / FILES[0]).read_bytes()
    assert Registry(tmp_path).resolve("diving-smes@1.0.0").representation == "smpl_body"
    bad = tmp_path / "bad.json"
    bad.write_text('{"mean": [0, 0], "basis": [[1, 1], [0, 1]], "eigenv": [1, 1]}')
    with pytest.raises(ArtifactFormatError, match="not orthonormal"):
        read_smes(bad)


def test_export_of_a_built_prior_uses_scatter(built):
    import json

    sp = built.artifact.spaces["twist"]
    data = json.loads(smes_text(built.artifact, "twist"))
    np.testing.assert_allclose(data["eigenv"], sp.eigenvalues * (sp.n_frames - 1))
    assert np.array(data["basis"]).shape == (69, sp.num_components)


# ------------------------------------------------------------------------------------------ hostile SMES files

def _valid_smes(D=69, K=3) -> dict:
    q, _ = np.linalg.qr(np.random.default_rng(3).normal(size=(D, K)))
    return {"mean": [0.1] * D, "basis": q.tolist(), "eigenv": [3.0, 2.0, 1.0][:K]}


def _with(key, index, literal) -> str:
    """SMES JSON text with the value at data[key][index...] replaced by a raw JSON literal (NaN, 1e400...)."""
    import json

    data = _valid_smes()
    marker = 123456.654321
    target = data[key]
    for i in index[:-1]:
        target = target[i]
    target[index[-1]] = marker
    return json.dumps(data).replace(repr(marker), literal)


def _dumps(**changes) -> str:
    import json

    return json.dumps({**_valid_smes(), **changes})


HOSTILE_SMES = {
    "nan-literal": (_with("mean", [4], "NaN"), "NaN is not a number"),
    "infinity-literal": (_with("eigenv", [0], "-Infinity"), "Infinity is not a number"),
    "1e400": (_with("eigenv", [1], "1e400"), r"'eigenv'\[1\] is inf"),
    "null-in-basis": (_with("basis", [7, 1], "null"), r"'basis'\[7\]\[1\] is null, not a number"),
    "null-eigenvalue": (_with("eigenv", [2], "null"), r"'eigenv'\[2\] is null"),
    "string-number": (_with("mean", [0], '"1.5"'), r"'mean'\[0\] is \"1.5\", not a number"),
    "boolean": (_with("eigenv", [0], "true"), r"'eigenv'\[0\] is true"),
    "huge-integer": (_with("mean", [1], "1" + "0" * 400), "integer too large"),
    "negative-eigenvalue": (_dumps(eigenv=[3.0, -2.0, 1.0]), r"eigenv\[1\] = -2 is negative"),
    "zero-eigenvalues": (_dumps(eigenv=[0.0, 0.0, 0.0]), "all zero"),
    "k-zero": (_dumps(basis=[[] for _ in range(69)], eigenv=[]), "K = 0 components"),
    "ragged-basis": (_dumps(basis=[[1.0, 0.0, 0.0]] + [[0.0, 1.0]] * 68), "rows have different lengths"),
    "basis-not-lists": (_dumps(basis=[1.0] * 69), "must be a list of lists"),
    "mean-not-list": (_dumps(mean={"a": 1}), "must be a list of numbers"),
    "deep-nesting": ('{"mean": ' + "[" * 200_000 + "]" * 200_000 + ', "basis": [], "eigenv": []}',
                     "nested too deeply"),
    "k-above-d": (_dumps(mean=[0.0, 0.0], basis=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), "1 <= K <= D"),
}


@pytest.mark.parametrize("case", sorted(HOSTILE_SMES))
def test_hostile_smes_is_refused_in_one_line(tmp_path, case):
    text, message = HOSTILE_SMES[case]
    path = tmp_path / f"{case}.json"
    path.write_text(text)
    with pytest.raises(ArtifactFormatError, match=message) as err:
        read_smes(path)
    assert str(err.value).startswith(str(path)) and "\n" not in str(err.value)
    with pytest.raises(ArtifactFormatError):
        priors.load(path)  # the trainer's path reads it the same way


def test_import_smes_cli_publishes_nothing_from_a_nan_basis(tmp_path, capsys):
    """NaN > 1e-6 is False: a basis of nulls (NaN) used to pass the orthonormality check and be published."""
    import cli

    data = _valid_smes()
    data["basis"] = [[None] * 3 for _ in range(69)]
    import json

    path = tmp_path / "nan.json"
    path.write_text(json.dumps(data))
    code = cli.main(["priors", "import-smes", str(path), "--name", "x", "--version", "1.0.0",
                     "--registry", str(tmp_path / "reg")])
    err = capsys.readouterr().err
    assert code == 1 and len(err.strip().splitlines()) == 1 and str(path) in err and "null" in err
    assert Registry(tmp_path / "reg").records() == []


def test_oversized_smes_is_refused_before_parsing(tmp_path, monkeypatch):
    from priors import smes

    path = tmp_path / "big.json"
    path.write_text('{"mean": [' + ",".join(["0"] * (smes.MAX_SMES_BYTES // 2 + 10)) + '], "basis": [], "eigenv": []}')
    monkeypatch.setattr(smes.json, "loads", lambda *a, **k: pytest.fail("parsed an oversized file"))
    with pytest.raises(ArtifactFormatError, match="larger than 4 MiB"):
        read_smes(path)
    with pytest.raises(ArtifactFormatError, match="is a folder"):
        read_smes(tmp_path)
