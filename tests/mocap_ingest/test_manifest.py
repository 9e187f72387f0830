"""session.toml: round trip, validation messages, folder scan, and `sportscap session init`."""
from __future__ import annotations

import pytest

from c3d_cases import write_simple
from cli import main
from core.errors import MissingFileError
from mocap_ingest.errors import ManifestError
from mocap_ingest.manifest import (ManifestTrial, SessionManifest, read_manifest, scan_session_folder,
                                   write_manifest)


def _manifest(tmp_path, **kw):
    base = dict(session_id="S-01", date="2026-12-13", athlete="A01", sex="female", sport="diving",
                marker_set="plug-in-gait-39", trials=(ManifestTrial("static", ("static.c3d",), "static"),
                                                      ManifestTrial("dive01", ("dive01.c3d",), "motion", "d.csv")),
                up_axis="+Z", folder=tmp_path)
    base.update(kw)
    return SessionManifest(**base)


def test_round_trip(tmp_path):
    m = _manifest(tmp_path)
    p = write_manifest(m, tmp_path)
    assert p.name == "session.toml" and 'format = "sportscap.session"' in p.read_text()
    back = read_manifest(tmp_path, check_files=False)
    assert back == m and back.folder == tmp_path
    with pytest.raises(ManifestError, match="already exists"):
        write_manifest(m, tmp_path)
    write_manifest(m, tmp_path, overwrite=True)


@pytest.mark.parametrize("kw,match", [
    ({"sex": "f"}, "session.sex 'f' must be one of female, male, neutral"),
    ({"date": "13/12/2026"}, "not an ISO date"),
    ({"athlete": "Jane Doe"}, "not a valid pseudonymous id"),
    ({"session_id": ""}, "not a valid id"),
    ({"up_axis": "up"}, "is not an axis"),
    ({"trials": (ManifestTrial("a", ("a.c3d",)), ManifestTrial("a", ("b.c3d",)))}, "duplicated trial names a"),
    ({"trials": (ManifestTrial("a", ("a.c3d",), "warmup"),)}, "kind 'warmup'"),
    ({"trials": (ManifestTrial("a", ("a.txt",)),)}, "lists no .c3d file"),
    ({"trials": (ManifestTrial("a", ("../a.c3d",)),)}, "relative to the session folder"),
])
def test_validation_names_the_field(tmp_path, kw, match):
    with pytest.raises(ManifestError, match=match):
        _manifest(tmp_path, **kw).validate()


def test_reading_bad_manifests(tmp_path):
    with pytest.raises(MissingFileError, match="no session manifest"):
        read_manifest(tmp_path)
    (tmp_path / "session.toml").write_text("format = [")
    with pytest.raises(ManifestError, match="not valid TOML"):
        read_manifest(tmp_path)
    (tmp_path / "session.toml").write_text('format = "sportscap.session"\nversion = 7\n[session]\nid = "x"\n')
    with pytest.raises(ManifestError, match="version 7 is not supported"):
        read_manifest(tmp_path)
    (tmp_path / "session.toml").write_text('[session]\nid = "x"\n')
    with pytest.raises(ManifestError, match="lacks date, athlete, sex, sport, marker_set"):
        read_manifest(tmp_path)
    write_manifest(_manifest(tmp_path), tmp_path, overwrite=True)
    with pytest.raises(ManifestError, match="'static.c3d' does not exist"):
        read_manifest(tmp_path)  # files are checked by default


def test_scan_folder(tmp_path):
    for n in ("static_cal.c3d", "dive 01.c3d", "dive02.c3d", "dive03.c3d"):
        write_simple(tmp_path / n, T=10)
    (tmp_path / "dive02.submotions.csv").write_text("x")
    (tmp_path / "dive02.labels.json").write_text("[]")   # the .submotions file wins
    (tmp_path / "dive03.labels.json").write_text("[]")   # the priors stage's name is found too
    m = scan_session_folder(tmp_path, athlete="A01", sex="male", sport="diving", marker_set="plug-in-gait-39")
    assert [(t.name, t.kind, t.annotation) for t in m.trials] == [
        ("dive-01", "motion", None), ("dive02", "motion", "dive02.submotions.csv"),
        ("dive03", "motion", "dive03.labels.json"), ("static_cal", "static", None)]
    assert m.session_id == tmp_path.name


def test_session_init_cli(tmp_path, capsys):
    write_simple(tmp_path / "static.c3d", T=10)
    write_simple(tmp_path / "dive01.c3d", T=10)
    args = ["session", "init", str(tmp_path), "--sport", "diving", "--athlete", "A01", "--sex", "female",
            "--marker-set", "plug-in-gait-39", "--id", "S-01", "--date", "2026-12-13"]
    assert main(args) == 0
    assert "session S-01, 2 trials (1 static)" in capsys.readouterr().out
    m = read_manifest(tmp_path)
    assert m.sex == "female" and [t.name for t in m.trials] == ["dive01", "static"]
    assert main(args) == 2  # exists: a usage-class error, one line
    err = capsys.readouterr().err
    assert "already exists" in err and err.count("\n") == 1
    assert main(args[:-4] + ["--sex", "x"]) == 2
    assert "session.sex 'x'" in capsys.readouterr().err
