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
