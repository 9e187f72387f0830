"""`sportscap priors ...` commands end to end (in-process through cli.main), with --json."""
from __future__ import annotations

import json

import numpy as np
import pytest

import cli
from priors.synthetic import make_synthetic_sequences


def run(capsys, *args):
    code = cli.main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def fits_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("fits")
    for s in make_synthetic_sequences(n_athletes=4, trials_per_athlete=1, frames_per_segment=40, seed=7):
        np.savez(root / f"{s.trial_id}.npz", poses=s.poses.reshape(-1, 72), betas=np.zeros(10),
                 trans=np.zeros((s.num_frames, 3)), mocap_framerate=120.0)
        (root / f"{s.trial_id}.labels.json").write_text(json.dumps(
            [{"start": i.start, "end": i.end, "label": i.label} for i in s.intervals]))
    return root


def test_build_list_show_pull_verify_diff_deprecate(capsys, tmp_path, fits_dir):
    reg = str(tmp_path / "reg")
    code, out, err = run(capsys, "priors", "build", "--fits", str(fits_dir), "--sport", "diving", "--name", "diving",
                         "--version", "1.0.0", "--registry", reg, "--body-model", "none-such.npz", "--json")
    assert code == 1 and "none-such.npz" in err and out == ""  # one-line error, nothing published
    code, out, err = run(capsys, "priors", "build", "--fits", str(fits_dir), "--sport", "diving", "--name", "diving",
                         "--version", "1.0.0", "--registry", reg, "--json")
    assert code == 0, err
    built = json.loads(out)
    assert built["status"] == "published" and built["spaces"]["general"]["k"] > built["spaces"]["twist"]["k"]
    code, out, _ = run(capsys, "priors", "build", "--fits", str(fits_dir), "--sport", "diving", "--name", "diving",
                       "--version", "1.1.0", "--variance", "0.99", "--registry", reg)
    assert code == 0 and "general space needs K=" in out
    code, out, _ = run(capsys, "priors", "list", "--registry", reg, "--json")
    assert [r["version"] for r in json.loads(out)] == ["1.0.0", "1.1.0"]
    code, out, _ = run(capsys, "priors", "show", "diving@1.0.0", "--registry", reg, "--json")
    assert json.loads(out)["digest"] == built["digest"] and json.loads(out)["taxonomy"] == "diving@1.0.0"
    code, out, _ = run(capsys, "priors", "pull", "diving@latest", "--to", str(tmp_path / "p"), "--registry", reg,
                       "--json")
    pulled = json.loads(out)["path"]
    assert pulled.endswith("diving@1.1.0.h5")
    code, out, _ = run(capsys, "priors", "verify", pulled, "--registry", reg, "--json")
    assert code == 0 and json.loads(out)["registry"]["matches"]
    code, out, _ = run(capsys, "priors", "diff", "diving@1.0.0", "diving@1.1.0", "--registry", reg, "--json")
    d = json.loads(out)
    assert code == 0 and d["spaces"]["twist"]["max_angle_deg"] < 90 and not d["same_content"]
    code, out, _ = run(capsys, "priors", "deprecate", "diving@1.1.0", "--reason", "test", "--registry", reg, "--json")
    assert code == 0 and json.loads(out)["deprecated"] == "test"
    code, out, _ = run(capsys, "priors", "show", "diving@latest", "--registry", reg, "--json")
    assert json.loads(out)["version"] == "1.0.0"


def test_smes_commands_and_errors(capsys, tmp_path, smes_dir):
    reg = str(tmp_path / "reg")
    src = smes_dir / "boxing_smpl_pose_pca.json"
    code, out, err = run(capsys, "priors", "import-smes", str(src), "--name", "boxing", "--version", "1.0.0",
                         "--registry", reg, "--json")
    assert code == 0, err
    assert "scatter" in json.loads(out)["assumptions"]
    dest = tmp_path / "out.json"
    code, out, _ = run(capsys, "priors", "export-smes", "boxing@1.0.0", "--out", str(dest), "--registry", reg)
    assert code == 0 and dest.read_bytes() == src.read_bytes()
    code, _, err = run(capsys, "priors", "import-smes", str(smes_dir / "diving_smpl_pose_pca.json"), "--name",
                       "boxing", "--version", "1.0.0", "--registry", reg)
    assert code == 1 and "immutable" in err and len(err.strip().splitlines()) == 1
    code, _, err = run(capsys, "priors", "show", "boxing@9.9.9", "--registry", reg)
    assert code == 1 and "versions: 1.0.0" in err
    code, _, err = run(capsys, "priors", "pull", "boxing@one", "--to", str(tmp_path), "--registry", reg)
    assert code == 2 and "not semantic" in err


def test_verify_refuses_a_tampered_file_in_one_line(capsys, tmp_path, built):
    import h5py

    from priors.artifact import write_artifact

    path = tmp_path / "x.h5"
    write_artifact(built.artifact, path)
    assert run(capsys, "priors", "verify", str(path), "--json")[0] == 0
    with h5py.File(path, "r+") as f:
        f.attrs["taxonomy_version"] = "9.9.9"
    code, out, err = run(capsys, "priors", "verify", str(path))
    assert code == 1 and out == "" and "digest mismatch" in err and len(err.strip().splitlines()) == 1


def test_diff_of_a_prior_with_itself_has_zero_angles(built):
    from priors.diff import diff_spaces, principal_angles_deg
    from priors.space import EmbeddingSpace

    sp = EmbeddingSpace(built.artifact)
    d = diff_spaces(sp, sp)
    assert d["same_content"] and all(s["max_angle_deg"] < 1e-5 for s in d["spaces"].values())
    a = np.eye(4)[:2]
    b = np.array([[1.0, 0, 0, 0], [0, np.cos(0.3), np.sin(0.3), 0]])
    np.testing.assert_allclose(sorted(principal_angles_deg(a, b)), [0.0, np.degrees(0.3)], atol=1e-6)
