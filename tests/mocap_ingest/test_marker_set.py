"""session.toml's marker_set is validated where it is written and read: a standard set or an existing layout file."""
from __future__ import annotations

import pytest

from c3d_cases import write_simple
from cli import main
from mocap_ingest.errors import ManifestError
from mocap_ingest.manifest import ManifestTrial, SessionManifest, read_manifest, write_manifest


def _write(folder, marker_set):
    write_simple(folder / "dive01.c3d", T=10)
    (folder / "session.toml").write_text(
        'format = "sportscap.session"\nversion = 1\n[session]\nid = "S-01"\ndate = "2026-12-13"\nathlete = "A01"\n'
        f'sex = "female"\nsport = "diving"\nmarker_set = "{marker_set}"\n'
        '[[trials]]\nname = "dive01"\nfiles = ["dive01.c3d"]\n')


def _layout_file(path):
    from body import load_body_arrays
    from body.markers import derive_layout, save_layout

    return save_layout(derive_layout(load_body_arrays("default"), "cmu-41"), path)


def test_an_unknown_marker_set_is_refused_when_read(tmp_path):
    _write(tmp_path, "pig39")
    with pytest.raises(ManifestError) as exc:
        read_manifest(tmp_path)
    msg = str(exc.value)
    assert "session.toml" in msg and "session.marker_set 'pig39'" in msg and "plug-in-gait-39" in msg
    assert "sportscap body layout" in msg and len(msg.splitlines()) == 1


def test_a_layout_file_relative_to_the_session_folder_is_accepted(tmp_path):
    _write(tmp_path, "layouts/cmu.json")
    with pytest.raises(ManifestError, match="no file .*layouts/cmu.json"):
        read_manifest(tmp_path)
    (tmp_path / "layouts").mkdir()
    (tmp_path / "layouts" / "cmu.json").write_text('{"labels": ["LASI"], "vertex_ids": [1]}')
    with pytest.raises(ManifestError, match="not a marker layout"):
        read_manifest(tmp_path)
    _layout_file(tmp_path / "layouts" / "cmu.json")
    assert read_manifest(tmp_path).marker_set == "layouts/cmu.json"


def test_write_manifest_refuses_an_unknown_marker_set(tmp_path):
    m = SessionManifest(session_id="S-01", date="2026-12-13", athlete="A01", sex="female", sport="diving",
                        marker_set="cmu41", trials=(ManifestTrial("dive01", ("dive01.c3d",)),), folder=tmp_path)
    with pytest.raises(ManifestError, match="session.marker_set 'cmu41'"):
        write_manifest(m, tmp_path)
    assert not (tmp_path / "session.toml").exists()


def test_session_init_validates_the_marker_set(tmp_path, capsys, monkeypatch):
    folder = tmp_path / "s"
    folder.mkdir()
    write_simple(folder / "dive01.c3d", T=10)
    args = ["session", "init", str(folder), "--sport", "diving", "--athlete", "A01", "--sex", "female", "--marker-set"]
    assert main(args + ["nope"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "session.marker_set 'nope'" in err and "cmu-41" in err
    assert not (folder / "session.toml").exists()
    # a layout file named from the current folder is stored relative to the session folder
    _layout_file(folder / "lab-cmu.json")
    monkeypatch.chdir(tmp_path)
    assert main(args + ["s/lab-cmu.json"]) == 0
    assert read_manifest(folder).marker_set == "lab-cmu.json"


def test_ingest_refuses_a_session_with_an_unknown_marker_set(tmp_path, capsys):
    (tmp_path / "s").mkdir()
    _write(tmp_path / "s", "pig39")
    store = tmp_path / "store"
    assert main(["ingest", str(tmp_path / "s"), "--store", str(store)]) == 1
    err = capsys.readouterr().err
    assert "session.marker_set 'pig39'" in err
    from mocap_ingest.store import Store

    with Store.open(store) as st:
        assert st.trials() == []


def test_a_simulated_session_declares_a_custom_layout_it_ships(tmp_path, capsys):
    from body.markers import load_layout
    from simulate import FaultConfig, simulate_session

    layout = _layout_file(tmp_path / "lab-cmu.json")
    sim = simulate_session(tmp_path / "sim", "diving", athletes=1, trials=0, seed=1, marker_set=str(layout),
                           faults=FaultConfig.clean())
    folder = sim.session_dirs[0]
    m = read_manifest(folder)
    assert m.marker_set == "marker-layout.json"
    assert load_layout(folder / m.marker_set).labels == load_layout(layout).labels
    assert main(["ingest", str(folder), "--store", str(tmp_path / "store")]) == 0
