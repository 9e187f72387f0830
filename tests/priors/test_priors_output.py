"""`priors build / list / show` as a person reads them: no dict reprs, ordinals, warnings prefixed, headers."""
from __future__ import annotations

import re

import numpy as np

import cli


def _fits(folder):
    """Three athletes' 'entry' trials (varied poses) and three constant 'twist' ones (a space left out)."""
    folder.mkdir()
    rng = np.random.default_rng(0)
    for a in range(3):
        np.savez(folder / f"A{a}_t.npz", poses=np.zeros((50, 72)), betas=np.zeros(10), mocap_framerate=120.0,
                 submotion="twist")
        np.savez(folder / f"B{a}_t.npz", poses=rng.normal(0, 0.2, (50, 72)), betas=np.zeros(10),
                 mocap_framerate=120.0, submotion="entry")
    return folder


def test_build_list_show_read_as_plain_text(tmp_path, capsys):
    fits, reg = _fits(tmp_path / "fits"), str(tmp_path / "reg")
    assert cli.main(["priors", "build", "--fits", str(fits), "--sport", "diving", "--name", "z", "--version",
                     "1.0.0", "--registry", reg, "--stride", "3"]) == 0
    out, err = capsys.readouterr()
    frames = [line.strip() for line in out.splitlines() if line.strip().startswith("frames:")]
    # 6 trials x 50 frames; frames 0, 3, ..., 48 of each are kept (17); no Python dict repr
    assert frames == ["frames: 300 read, 102 kept; dropped: 198 between strides (every 3rd frame kept)"], out
    assert "{" not in out and "dropped frames" not in out and "None" not in out
    warnings = err.strip().splitlines()
    assert warnings and all(w.startswith("sportscap: warning: ") for w in warnings), err
    assert any("space 'twist' not built: zero variance" in w for w in warnings)

    assert cli.main(["priors", "list", "--registry", reg]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["prior", "representation", "digest", "published"] and lines[1].startswith("z@1.0.0 ")
    assert cli.main(["priors", "show", "z@1.0.0", "--registry", reg]) == 0
    rows = dict(line.split(None, 1) if " " in line.strip() else (line, "") for line in capsys.readouterr().out.splitlines())
    assert rows["parent_version"].strip() == "-"

    empty = str(tmp_path / "empty-reg")
    assert cli.main(["priors", "list", "--registry", empty]) == 0
    assert capsys.readouterr().out.startswith("no priors published")


def test_frames_line_names_every_reason():
    from commands.priors import _frames_line

    line = _frames_line({"total_frames": 100, "mirrored": True,
                         "dropped": {"nan": 1, "invalid": 2, "residual": 3, "outliers": 0, "unlabeled": 4,
                                     "stride": 0}}, 1)
    assert line == ("frames: 100 read, 90 kept (+ as many mirrored); dropped: 1 without a pose (NaN), 2 the fit "
                    "marks invalid, 3 over --max-residual-mm, 4 without a sub-motion label")
    assert not re.search(r"[{}\[\]]", line)
    assert _frames_line({"total_frames": 5, "dropped": {"nan": 0}}, 1).endswith("dropped: none")
