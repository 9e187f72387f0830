"""Marker layouts: the shipped ones on the default model, derivation on other topologies, files, aliases, real C3D labels."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from body import load_body_arrays
from body.arrays import SMPL_JOINT_NAMES, SMPLArrays
from body.markers import (
    ALIASES, DEFAULT_OFFSET_M, MARKER_SETS, LayoutFormatError, LayoutMismatchError, available_layouts,
    best_layout_for, canonical_label, derive_layout, is_unlabeled, known_labels, load_layout, save_layout,
)
from core.errors import MissingFileError, UserInputError

# label -> (joint it must lie near, max distance in metres) on the default model
NEAR = {"LKNE": ("left_knee", 0.08), "RKNE": ("right_knee", 0.08), "LANK": ("left_ankle", 0.06),
        "RANK": ("right_ankle", 0.06), "LELB": ("left_elbow", 0.06), "RELB": ("right_elbow", 0.06),
        "LWRA": ("left_wrist", 0.05), "LWRB": ("left_wrist", 0.05), "RWRA": ("right_wrist", 0.05),
        "LSHO": ("left_shoulder", 0.08), "RSHO": ("right_shoulder", 0.08), "C7": ("neck", 0.08),
        "LFHD": ("head", 0.16), "RBHD": ("head", 0.16), "LTOE": ("left_foot", 0.06), "RHEE": ("right_ankle", 0.1),
        "LASI": ("left_hip", 0.16), "RPSI": ("right_hip", 0.16), "LFIN": ("left_hand", 0.06)}


@pytest.fixture(scope="module")
def arrays() -> SMPLArrays:
    return load_body_arrays("default")


@pytest.fixture(scope="module")
def joints(arrays) -> dict[str, np.ndarray]:
    j = arrays.J_regressor @ arrays.v_template
    return {n: j[i] for i, n in enumerate(SMPL_JOINT_NAMES)}


@pytest.mark.parametrize("name", ["plug-in-gait-39", "cmu-41", "full-body-57"])
def test_shipped_layout_matches_the_default_model_and_the_rules(name, arrays, joints):
    lay = load_layout(name)
    assert lay.name == name and len(lay) == int(name.rsplit("-", 1)[1])
    assert lay.model_id == arrays.model_id and lay.model_digest == arrays.digest
    assert lay.labels == MARKER_SETS[name] and len(set(lay.labels)) == len(lay)
    assert lay.vertex_ids.dtype == np.int64 and np.all((lay.vertex_ids >= 0) & (lay.vertex_ids < arrays.num_vertices))
    assert np.all(lay.offsets_m > 0) and np.all(lay.offsets_m < 0.03)
    assert all(rule for rule in lay.rules)
    # the shipped file is what the rules give today (regenerate with `make default-body-model`)
    derived = derive_layout(arrays, name)
    assert np.array_equal(derived.vertex_ids, lay.vertex_ids)
    pos = arrays.v_template[lay.vertex_ids]
    for label, p in zip(lay.labels, pos):
        if label[0] == "L":
            assert p[0] > 0.02, label
        if label[0] == "R":  # RBAK included: it sits on the right scapula
            assert p[0] < -0.02, label
        if label in NEAR:
            joint, dist = NEAR[label]
            assert np.linalg.norm(p - joints[joint]) < dist, (label, np.linalg.norm(p - joints[joint]))
    L = dict(zip(lay.labels, pos))
    assert L["C7"][2] < joints["neck"][2] and L["CLAV"][2] > joints["neck"][2]  # back vs front
    assert L["LASI"][2] > L["LPSI"][2] and L["STRN"][1] < L["CLAV"][1] < L["C7"][1]
    assert L["LHEE"][2] < L["LANK"][2] < L["LTOE"][2] and L["LFHD"][2] > L["LBHD"][2]


def test_left_and_right_markers_mirror_each_other(arrays):
    lay = load_layout("cmu-41")
    pos = dict(zip(lay.labels, arrays.v_template[lay.vertex_ids]))
    for label in lay.labels:
        if label.startswith("L") and "R" + label[1:] in pos:
            assert np.allclose(pos[label] * [-1, 1, 1], pos["R" + label[1:]], atol=0.01), label


def test_derive_on_a_decimated_topology(arrays):
    """Rules use joints and geometry only: they work on another mesh of the same body (every 2nd vertex)."""
    from scipy.spatial import cKDTree

    keep = np.arange(0, arrays.num_vertices, 2)
    sub = arrays.v_template[keep]
    w = arrays.weights[keep]
    # the same joint regressor, each weight moved to the nearest kept vertex
    _, nearest = cKDTree(sub).query(arrays.v_template)
    R = np.zeros((24, keep.size))
    np.add.at(R.T, nearest, arrays.J_regressor.T)
    other = SMPLArrays(v_template=sub, shapedirs=arrays.shapedirs[keep], posedirs=None, J_regressor=R,
                       weights=w / w.sum(1, keepdims=True), parents=arrays.parents, faces=np.zeros((0, 3), np.int64),
                       joint_names=arrays.joint_names, model_id="test-decimated", meta={})
    lay = derive_layout(other, "plug-in-gait-39")
    ref = load_layout("plug-in-gait-39")
    d = np.linalg.norm(sub[lay.vertex_ids] - arrays.v_template[ref.vertex_ids], axis=1)
    assert np.median(d) < 0.02 and d.max() < 0.06, dict(zip(lay.labels, np.round(d, 3)))
    # load_layout by name on a non-default model derives it
    assert np.array_equal(load_layout("plug-in-gait-39", other).vertex_ids, lay.vertex_ids)


def test_save_load_round_trip_and_mismatch(tmp_path, arrays):
    lay = derive_layout(arrays, "cmu-41", offset_m=0.012)
    path = save_layout(lay, tmp_path / "cmu.json")
    back = load_layout(str(path), arrays)
    assert back.labels == lay.labels and np.array_equal(back.vertex_ids, lay.vertex_ids)
    assert np.allclose(back.offsets_m[back.labels.index("LKNE")], 0.012)
    assert back.offsets_m[back.labels.index("LWRA")] > 0.012  # wrist-bar markers keep their own offset
    doc = json.loads(path.read_text())
    assert doc["format"] == "sportscap-marker-layout" and doc["version"] == 1 and "rules_doc" in doc
    other = SMPLArrays(**{**{k: getattr(arrays, k) for k in ("v_template", "shapedirs", "posedirs", "J_regressor",
                                                              "weights", "parents", "faces", "joint_names")},
                          "v_template": arrays.v_template * 1.01, "model_id": "scaled", "meta": {}})
    with pytest.raises(LayoutMismatchError, match="scaled"):
        load_layout(path, other)


def test_bad_layout_files(tmp_path):
    with pytest.raises(MissingFileError):
        load_layout(tmp_path / "nope.json")
    with pytest.raises(UserInputError):
        load_layout("no-such-set")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(LayoutFormatError, match="JSON"):
        load_layout(bad)
    bad.write_text(json.dumps({"format": "sportscap-marker-layout", "version": 99}))
    with pytest.raises(LayoutFormatError, match="version 99"):
        load_layout(bad)
    bad.write_text(json.dumps({"format": "sportscap-marker-layout", "version": 1, "name": "x", "model_id": "m",
                               "model_digest": "d", "labels": ["LASI", "RASI"], "vertex_ids": [1],
                               "offsets_m": [0.01, 0.01]}))
    with pytest.raises(LayoutFormatError, match="2 labels, 1 vertex ids"):
        load_layout(bad)
    with pytest.raises(UserInputError):
        derive_layout(load_body_arrays("default"), "nope")


def test_known_labels_and_best_layout():
    assert available_layouts() == ("plug-in-gait-39", "cmu-41", "full-body-57")
    k = known_labels()
    assert {"LASI", "RBAK", "LTIB", "LSHN", "LMT5", "C7"} <= k and "LFWT" not in k
    name, matched, unmatched = best_layout_for(["male:LFWT", "male:LSHN", "male:RBAC", "male:LMT5", "*3", "FOO"])
    assert name == "cmu-41" and matched == ("LASI", "LSHN", "RBAK", "LMT5") and unmatched == ("FOO",)
    name, matched, _ = best_layout_for(["Derrick:LTIB", "Derrick:LASI"])
    assert name == "plug-in-gait-39" and matched == ("LTIB", "LASI")


def test_alias_table_is_consistent():
    for raw, canon in ALIASES.items():
        assert canon in known_labels(), (raw, canon)       # every alias lands on a layout label
        assert canon not in ALIASES                        # no chains
        assert raw not in known_labels()                   # an alias never shadows a canonical label
    assert canonical_label("male:LFWT") == "LASI" and canonical_label("RBAC") == "RBAK"
    assert canonical_label("L_IAS") == "LASI" and canonical_label("r should") == "RSHO"
    assert canonical_label("LSHN") == "LSHN" and canonical_label("LTIB") == "LTIB"  # different markers
    assert canonical_label("pLeftAcromion") == "LSHO" and canonical_label("L.Knee") == "LKNE"


@pytest.mark.parametrize("rel, expect", [("cmu/135_02.c3d", "cmu-41"),
                                         ("kineticstoolkit/kinematics_tennis_serve.c3d", "plug-in-gait-39")])
def test_real_c3d_labels_resolve(c3d_dir, rel, expect):
    ezc3d = pytest.importorskip("ezc3d")
    c = ezc3d.c3d(str(c3d_dir / rel))
    raw = [l for l in c["parameters"]["POINT"]["LABELS"]["value"] if not is_unlabeled(l)]
    assert raw
    name, matched, unmatched = best_layout_for(raw)
    assert name == expect and unmatched == () and len(matched) == len(raw)
    lay = load_layout(name)
    for label in raw:
        lay.index(label)  # raises if a label does not resolve
    assert DEFAULT_OFFSET_M == pytest.approx(0.0095)


@pytest.mark.parametrize("kw", [{}, {"rings": 11, "around": 22}])
def test_rules_place_every_marker_on_the_toy_tube_body(kw):
    """Another SMPL-format topology altogether (body.testing's tube body): every rule finds its side and segment."""
    from body.testing import make_toy_smpl_arrays

    toy = make_toy_smpl_arrays(**kw)
    j = toy.J_regressor @ toy.v_template
    for name in available_layouts():
        lay = derive_layout(toy, name)
        pos = toy.v_template[lay.vertex_ids]
        if kw:  # a mesh about SMPL's density: every marker on its own vertex
            assert len(set(lay.vertex_ids.tolist())) == len(lay)
        for label, p in zip(lay.labels, pos):
            if label.startswith("L"):
                assert p[0] > 0, label
            if label.startswith("R"):
                assert p[0] < 0, label
        knee = j[SMPL_JOINT_NAMES.index("left_knee")]
        assert np.linalg.norm(pos[lay.labels.index("LKNE")] - knee) < 0.12


def test_cli_body_layout_writes_a_derived_layout(tmp_path, capsys):
    import cli
    from body.testing import make_toy_smpl_arrays, write_smplx_npz

    toy = make_toy_smpl_arrays(rings=11, around=22)
    model = write_smplx_npz(toy, tmp_path / "toy.npz")
    out = tmp_path / "toy-cmu.json"
    assert cli.main(["body", "layout", "--body-model", str(model), "--marker-set", "cmu-41", "--out", str(out)]) == 0
    assert "41 markers" in capsys.readouterr().out
    lay = load_layout(out, load_body_arrays(model))
    assert lay.name == "cmu-41" and len(lay) == 41
    assert cli.main(["body", "layout", "--marker-set", "nope", "--out", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "nope" in err and not (tmp_path / "x.json").exists()


def test_resolve_layout_checks_every_file_against_the_model(tmp_path, arrays):
    """One reader for every user of vertex ids: names derive or ship, files must be made for this model."""
    from body.markers import resolve_layout

    assert resolve_layout("cmu-41", arrays).name == "cmu-41"
    path = save_layout(derive_layout(arrays, "cmu-41"), tmp_path / "sub" / "cmu.json")
    assert resolve_layout("cmu.json", arrays, base_dir=tmp_path / "sub").labels == load_layout("cmu-41").labels
    other = SMPLArrays(**{**{k: getattr(arrays, k) for k in ("v_template", "shapedirs", "posedirs", "J_regressor",
                                                              "weights", "parents", "faces", "joint_names")},
                          "v_template": arrays.v_template * 1.01, "model_id": "scaled", "meta": {}})
    with pytest.raises(LayoutMismatchError) as exc:
        resolve_layout(path, other, model_ref="scaled.npz")
    msg = str(exc.value)
    assert "cmu.json" in msg and "default-anny-smpl24" in msg and "scaled" in msg and len(msg.splitlines()) == 1
    assert "sportscap body layout --body-model scaled.npz --marker-set cmu-41" in msg
    assert resolve_layout("cmu-41", other).model_digest == other.digest  # a name derives on the other model
    plain = tmp_path / "plain.json"  # what the fitter's second reader used to take: no format, no model
    plain.write_text(json.dumps({"name": "x", "labels": ["LASI"], "vertex_ids": [1]}))
    with pytest.raises(LayoutFormatError, match="not a marker layout"):
        resolve_layout(plain, arrays)


def test_resolve_layout_takes_a_layout_object_or_the_best_match_for_the_labels(arrays):
    """The fitter's layout argument: a MarkerLayout (its model checked), a name or file, or None = best match."""
    from body.markers import resolve_layout

    cmu = derive_layout(arrays, "cmu-41")
    assert resolve_layout(cmu, arrays) is cmu
    pig = ["LFHD", "RFHD", "LASI", "RASI", "LKNE", "LANK", "LTHI", "LTIB", "RTHI", "RTIB"]
    assert resolve_layout(None, arrays, labels=pig).name == "plug-in-gait-39"
    with pytest.raises(LayoutMismatchError, match="made for body model"):
        resolve_layout(dataclasses.replace(cmu, model_digest="0" * 64), arrays)


def test_layout_digest_is_the_identity_the_fit_records_store(arrays):
    """labels, int64 vertex ids and offsets rounded to 1e-6 m: the values stored fits were keyed with."""
    assert load_layout("plug-in-gait-39").digest == "41d13b47cea98290"
    assert load_layout("cmu-41").digest == "0437bc55bd649dcd"
    lay = load_layout("cmu-41")
    nudged = dataclasses.replace(lay, offsets_m=lay.offsets_m + 1e-9, rules=("",) * len(lay))
    assert nudged.digest == lay.digest  # sub-micrometre noise and the rule texts are not the layout's identity
    assert dataclasses.replace(lay, vertex_ids=lay.vertex_ids[::-1].copy()).digest != lay.digest


def test_check_marker_set(tmp_path, arrays):
    from body.markers import check_marker_set

    assert check_marker_set("plug-in-gait-39") is None
    save_layout(derive_layout(arrays, "cmu-41"), tmp_path / "cmu.json")
    assert check_marker_set("cmu.json", tmp_path) == tmp_path / "cmu.json"
    with pytest.raises(UserInputError, match="neither a known marker set nor an existing layout file"):
        check_marker_set("pig39", tmp_path)
    with pytest.raises(UserInputError, match="no file"):
        check_marker_set("gone.json", tmp_path)
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(LayoutFormatError, match="not a marker layout"):
        check_marker_set("bad.json", tmp_path)


def test_cli_body_layout_without_offset_uses_the_library_default(tmp_path, monkeypatch):
    # the command restates no offset: write_derived_layout's own default (DEFAULT_OFFSET_M) applies
    import inspect

    import body.markers as markers
    import cli
    import commands.body_layout as cmd
    from body.markers.layouts import DEFAULT_OFFSET_M

    calls = []

    class Fake:
        name, model_id, model_digest = "cmu-41", "m", "0" * 12

        def __len__(self):
            return 0

    monkeypatch.setattr(markers, "write_derived_layout", lambda *a, **k: calls.append((a, k)) or Fake())
    assert cli.main(["body", "layout", "--out", str(tmp_path / "l.json")]) == 0
    assert calls[-1][0][3:] == () and calls[-1][1] == {}  # nothing restated: no offset passed at all
    assert cli.main(["body", "layout", "--out", str(tmp_path / "l.json"), "--offset-m", "0.012"]) == 0
    assert calls[-1][1] == {"offset_m": 0.012}
    assert f"the library's {DEFAULT_OFFSET_M * 1000:g} mm" in inspect.getsource(cmd)
