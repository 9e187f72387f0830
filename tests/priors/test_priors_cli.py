"""`sportscap priors ...` commands end to end (in-process through cli.main), with --json."""
from __future__ import annotations

import json
from pathlib import Path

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
    assert json.loads(out)["digest"] == built["digest"] and json.loads(out)["taxonomy"] == "diving@1.1.0"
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


def test_plain_user_mistakes_are_one_line_errors(capsys, tmp_path, fits_dir):
    """Issue 15.9: each of these used to end in a traceback (file name too long, IsADirectoryError,
    UnicodeDecodeError, NotADirectoryError)."""
    binary = tmp_path / "prog"
    binary.write_bytes(b"\x7fELF\x02\x01\x01\x00" + bytes(range(256)) * 4)
    as_file = tmp_path / "registry-file"
    as_file.write_text("")
    long_name = "x" * 300
    build = ["priors", "build", "--fits", str(fits_dir), "--name", "d", "--registry", str(tmp_path / "reg")]
    cases = [
        (build + ["--sport", "diving", "--version", "1" * 400 + ".0.0"], 2, "404 characters long; at most 64"),
        (build + ["--sport", str(tmp_path), "--version", "1.0.0"], 2, "is a folder, not a taxonomy .toml"),
        (build + ["--sport", str(binary), "--version", "1.0.0"], 2, "not UTF-8 text; a program or binary"),
        (build + ["--sport", "diving", "--version", "1.0.0", "--taxonomy", str(tmp_path)], 2, "is a folder"),
        (build + ["--sport", "diving", "--version", "1.0.0", "--registry", str(as_file)], 2,
         f"registry {as_file} is a file, not a folder"),
        (build + ["--sport", "diving", "--version", "1.0.0", "--out", str(tmp_path)], 2,
         "is a folder; the prior artifact needs a file name"),
        (build + ["--sport", "diving", "--version", "1.0.0", "--out", str(tmp_path / f"{long_name}.h5")], 1,
         "cannot write the prior artifact (File name too long)"),
        (["priors", "verify", str(tmp_path / f"{long_name}.h5")], 1, "cannot read the prior artifact"),
        (["priors", "show", str(tmp_path)], 1, "is a folder, not a prior artifact"),
    ]
    if Path("/bin/true").is_file():
        cases.append((build + ["--sport", "/bin/true", "--version", "1.0.0"], 2, "not a taxonomy .toml file"))
    for args, want_code, message in cases:
        code, out, err = run(capsys, *args)
        assert code == want_code and message in err and len(err.strip().splitlines()) == 1, (args[-2:], err)
    assert not (tmp_path / "reg").exists() or not list((tmp_path / "reg").glob("*/*.h5"))


def test_zero_variance_fits_are_refused_before_publishing(capsys, tmp_path):
    """All frames one pose (failed fits): used to publish, then crash printing explained=None."""
    fits = tmp_path / "fits"
    fits.mkdir()
    for a in range(3):
        np.savez(fits / f"A{a}_t.npz", poses=np.zeros((50, 72)), betas=np.zeros(10), mocap_framerate=120.0,
                 submotion="twist")
    reg = tmp_path / "reg"
    code, out, err = run(capsys, "priors", "build", "--fits", str(fits), "--sport", "diving", "--name", "z",
                         "--version", "1.0.0", "--registry", str(reg))
    assert code == 1 and out == "" and len(err.strip().splitlines()) == 1
    assert "zero variance: all 150 frames are the same pose" in err
    assert not list(reg.glob("*/*.h5"))
    # one constant sub-motion among varied ones is left out with a warning, the rest is built
    rng = np.random.default_rng(0)
    for a in range(3):
        np.savez(fits / f"B{a}_t.npz", poses=rng.normal(0, 0.2, (50, 72)), betas=np.zeros(10),
                 mocap_framerate=120.0, submotion="entry")
    code, out, err = run(capsys, "priors", "build", "--fits", str(fits), "--sport", "diving", "--name", "z",
                         "--version", "1.0.0", "--registry", str(reg))
    assert code == 0, err
    assert "space 'twist' not built: zero variance" in err and "explained=" in out


class _Captured(Exception):
    pass


def _capture_build_config(monkeypatch, tmp_path):
    """Run `priors build` up to build_prior and return the BuildConfig the command's options gave."""
    import priors.actions as actions
    import priors.sources as sources

    seen = {}

    def fake_build_prior(seqs, tax, config, arrays):
        seen["config"] = config
        raise _Captured

    monkeypatch.setattr(actions, "_body_model", lambda spec, needed: (None, ()))
    monkeypatch.setattr(sources, "sequences_from_npz_folder", lambda *a, **k: [])
    monkeypatch.setattr(actions, "build_prior", fake_build_prior)

    def run_build(*extra):
        seen.clear()
        with pytest.raises(_Captured):
            cli.main(["priors", "build", "--fits", str(tmp_path), "--sport", "diving", "--name", "diving",
                      "--version", "1.0.0", "--out", str(tmp_path / "p.h5"), *extra])
        return seen["config"]
    return run_build


def test_build_without_options_uses_the_library_defaults(monkeypatch, tmp_path):
    # the command restates no default: variance and the quality gate come from BuildConfig / GateConfig
    from priors.bins import GateConfig
    from priors.build import BuildConfig
    from priors.pca import DEFAULT_VARIANCE

    run_build = _capture_build_config(monkeypatch, tmp_path)
    config = run_build()
    assert config.variance == BuildConfig("x", "1.0.0").variance == DEFAULT_VARIANCE
    assert config.binning.gate == GateConfig()
    library = BuildConfig("x", "1.0.0")
    assert (config.representation, config.split_by, config.binning.stride) == (
        library.representation, library.split_by, library.binning.stride)
    config = run_build("--variance", "0.8", "--max-residual-mm", "12", "--max-outlier-frac", "0")
    assert config.variance == 0.8 and config.binning.gate == GateConfig(12.0, 0.0)  # 0 is given, not dropped


def test_build_command_passes_only_what_was_given(monkeypatch, tmp_path):
    import priors.actions as actions

    seen = {}
    monkeypatch.setattr(actions, "build", lambda **kw: seen.update(kw) or (_ for _ in ()).throw(_Captured()))
    with pytest.raises(_Captured):
        cli.main(["priors", "build", "--fits", str(tmp_path), "--sport", "diving", "--name", "d", "--version", "1.0.0"])
    assert all(seen[k] is None for k in ("variance", "max_residual_mm", "max_outlier_frac", "representation",
                                         "stride", "split_by"))


def test_build_help_states_the_library_defaults(capsys):
    from priors.bins import GateConfig
    from priors.pca import DEFAULT_VARIANCE

    import commands.priors as cmd
    import inspect
    src = inspect.getsource(cmd.build)
    assert f"the library's {DEFAULT_VARIANCE}" in src
    assert f"the library's {GateConfig().max_residual_mm:g} mm" in src
    assert f"the library's {GateConfig().max_outlier_frac}" in src
    from priors.build import BuildConfig
    library = BuildConfig("x", "1.0.0")
    for v in (library.representation, library.split_by, library.binning.stride):
        assert f"the library's {v})" in src, v
