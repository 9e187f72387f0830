"""Duplicated labels told apart by POINT:DESCRIPTIONS, the refusal's label-map recipe, and the label map
itself (session.toml [labels], `ingest --label-map`)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from c3d_cases import LABELS, rename_label, write_simple
from cli import main
from mocap_ingest.c3d_read import read_trial
from mocap_ingest.errors import C3DFormatError, ManifestError
from mocap_ingest.manifest import ManifestTrial, SessionManifest, read_manifest, write_manifest

MEDIAL = {25: 14, 26: 16, 27: 20, 28: 22}  # Walk1: RKNE/RANK/LKNE/LANK medial copy -> its lateral marker


def _cortex_static(c3d_dir, out, *, descriptions=True):
    """The Cortex Walk1 file with its medial knee/ankle copies carrying data (as in a static or a jump)."""
    ezc3d = pytest.importorskip("ezc3d")
    c = ezc3d.c3d(str(c3d_dir / "c3d_org/sample00_MAC_Walk1.c3d"))
    pts, res = c["data"]["points"], c["data"]["meta_points"]["residuals"]
    for med, lat in MEDIAL.items():
        pts[:3, med] = pts[:3, lat] + np.array([[0.0], [-100.0], [0.0]])  # 10 cm medial
        res[0, med] = res[0, lat]
    c["data"]["points"], c["data"]["meta_points"]["residuals"] = pts, res
    if not descriptions:
        n = len(c["parameters"]["POINT"]["LABELS"]["value"])
        c["parameters"]["POINT"]["DESCRIPTIONS"]["value"] = tuple("" for _ in range(n))
    c.write(str(out))
    return out


def test_medial_copies_told_apart_by_descriptions_get_distinct_labels(c3d_dir, tmp_path):
    t = read_trial(_cortex_static(c3d_dir, tmp_path / "static.c3d"))
    for side in "RL":
        for joint in ("KNE", "ANK"):
            assert t.labels.count(f"{side}{joint}") == 1 and t.labels.count(f"{side}{joint}M") == 1
            lat, med = t.marker_index(f"{side}{joint}"), t.marker_index(f"{side}{joint}M")
            assert np.nanmedian(np.linalg.norm(t.markers[:, lat] - t.markers[:, med], axis=1)) == pytest.approx(0.1, abs=1e-3)
    (w,) = [w for w in t.warnings if "POINT:DESCRIPTIONS" in w]
    assert "RKNE -> RKNEM" in w and "LANK -> LANKM" in w


def test_copies_nothing_tells_apart_are_refused_with_a_label_map_recipe_that_works(c3d_dir, tmp_path):
    p = _cortex_static(c3d_dir, tmp_path / "static.c3d", descriptions=False)
    with pytest.raises(C3DFormatError) as e:
        read_trial(p)
    msg = str(e.value)
    assert "duplicated labels LANK, LKNE, RANK, RKNE" in msg and "\n" not in msg
    assert "--label-map 'RKNE#2=RKNEM'" in msg and '[labels] "RKNE#2" = "RKNEM"' in msg
    t = read_trial(p, label_map={"RKNE#2": "RKNEM", "RANK#2": "RANKM", "LKNE#2": "LKNEM", "LANK#2": "LANKM"})
    assert {"RKNEM", "RANKM", "LKNEM", "LANKM"} <= set(t.labels) and t.labels.count("RKNE") == 1
    assert any(c.startswith("label map: RKNE#2 -> RKNEM") for c in t.conversions)


def test_duplicated_known_label_refusal_names_the_copy(tmp_path):
    p = write_simple(tmp_path / "d.c3d", labels=LABELS[:-1] + ["LASX"])
    rename_label(p, "LASX", "LASI")
    with pytest.raises(C3DFormatError, match=r"--label-map 'LASI#2=LASIM'"):
        read_trial(p, safe=False)


def test_label_map_renames_and_can_be_subject_specific(tmp_path):
    p = write_simple(tmp_path / "m.c3d", labels=LABELS[:-1] + ["RTOE_X"], subject="A01")
    t = read_trial(p, label_map={"rtoe x": "RTOE"})  # keys are matched normalized
    assert t.labels[-1] == "RTOE" and "RTOE" not in t.unknown_labels
    assert read_trial(p, label_map={"B02:RTOE_X": "RTOE"}).labels[-1] == "RTOEX"  # another subject's entry


def _session(tmp_path, labels):
    folder = tmp_path / "sess"
    folder.mkdir()
    write_simple(folder / "trial1.c3d", labels=LABELS[:-1] + ["RTOE_M"])
    m = SessionManifest(session_id="S1", date="2026-01-02", athlete="A01", sex="female", sport="diving",
                        marker_set="plug-in-gait-39", trials=(ManifestTrial("trial1", ("trial1.c3d",)),),
                        folder=folder, labels=labels)
    write_manifest(m, folder)
    return folder


def test_session_toml_labels_round_trip_and_apply(tmp_path, capsys):
    folder = _session(tmp_path, {"RTOE_M": "RTOE"})
    text = (folder / "session.toml").read_text()
    assert "[labels]" in text and 'RTOE_M = "RTOE"' in text
    assert read_manifest(folder).labels == {"RTOE_M": "RTOE"}
    store = tmp_path / "store"
    assert main(["ingest", str(folder), "--store", str(store), "--json"]) == 0
    (res,) = json.loads(capsys.readouterr().out)["results"]
    assert res["details"][0]["matched"] == len(LABELS) and res["details"][0]["unknown_labels"] == []


@pytest.mark.parametrize("labels,match", [({"": "X"}, "is not a label"), ({"A#0": "B"}, "is not a label"),
                                          ({"A": ""}, "the new label must be"), ({"A": 3}, "the new label must be")])
def test_bad_label_maps_are_refused_naming_the_entry(tmp_path, labels, match):
    (tmp_path / "session.toml").write_text(
        'format = "sportscap.session"\nversion = 1\n[session]\nid = "S1"\ndate = "2026-01-02"\nathlete = "A01"\n'
        'sex = "male"\nsport = "x"\nmarker_set = "cmu-41"\n[[trials]]\nname = "t"\nfiles = ["t.c3d"]\n'
        "[labels]\n" + "\n".join(f"{json.dumps(k)} = {json.dumps(v)}" for k, v in labels.items()) + "\n")
    with pytest.raises(ManifestError, match=match):
        read_manifest(tmp_path, check_files=False)


def test_cli_label_map_inline_and_from_a_file_and_a_changed_map_rereads(tmp_path, capsys):
    (tmp_path / "lab").mkdir()
    p = write_simple(tmp_path / "lab" / "t.c3d", labels=LABELS[:-1] + ["RTOE_M"])
    store = tmp_path / "store"
    assert main(["ingest", str(p), "--store", str(store), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["results"][0]["details"][0]["unknown_labels"] == ["RTOEM"]
    assert main(["ingest", str(p), "--store", str(store), "--json", "--label-map", "RTOE_M=RTOE"]) == 0
    (res,) = json.loads(capsys.readouterr().out)["results"]
    assert res["status"] == "new revision" and res["details"][0]["unknown_labels"] == []
    mapfile = tmp_path / "labels.toml"
    mapfile.write_text('[labels]\n"RTOE_M" = "RTOE"\n')
    assert main(["ingest", str(p), "--store", str(store), "--json", "--label-map", str(mapfile)]) == 0
    assert json.loads(capsys.readouterr().out)["results"][0]["status"] == "unchanged"  # the same map
    assert main(["ingest", str(p), "--store", str(store), "--label-map", "RTOE_M"]) == 2
    assert "is not OLD=NEW" in capsys.readouterr().err



def test_a_session_whose_files_need_its_label_map_ingests_and_a_changed_map_is_the_reason(tmp_path, capsys):
    """The session's up-axis pass reads the files with the session's label map too: a file with duplicated
    labels that only the map makes readable ingests; a changed map is a new revision saying so."""
    folder = tmp_path / "sess"
    folder.mkdir()
    p = write_simple(folder / "trial1.c3d", labels=LABELS[:-1] + ["LASX"])
    rename_label(p, "LASX", "LASI")
    m = SessionManifest(session_id="S1", date="2026-01-02", athlete="A01", sex="female", sport="diving",
                        marker_set="plug-in-gait-39", trials=(ManifestTrial("trial1", ("trial1.c3d",)),),
                        folder=folder, labels={"LASI#2": "LASIM"})
    write_manifest(m, folder)
    store = tmp_path / "store"
    assert main(["ingest", str(folder), "--store", str(store), "--json"]) == 0
    (res,) = json.loads(capsys.readouterr().out)["results"]
    assert res["status"] == "ingested"
    assert main(["ingest", str(folder), "--store", str(store), "--json", "--label-map", "LASI#2=LASIX"]) == 0
    (res,) = json.loads(capsys.readouterr().out)["results"]
    assert res["status"] == "new revision" and "label map changed" in json.dumps(res)
