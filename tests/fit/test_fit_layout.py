"""The fitter's layout: --layout, else the session's declared marker_set, else (files without a manifest) the
best match; every layout file through body.markers.resolve_layout, which refuses one made for another model."""
from __future__ import annotations

import json

import numpy as np
import pytest

import cli
from body.loaders import load_body_arrays
from body.markers import LayoutMismatchError, MarkerLayout, save_layout
from body.testing import make_toy_smpl_arrays, write_smplx_npz
from mocap_ingest.c3d_write import write_c3d
from simulate.synthetic_trial import make_synthetic_trial
from mocap_ingest.store import Store

FAST = {"calib_frames": 10, "calib_iters": 3, "anneal": (1.0, 0.25)}


@pytest.fixture
def fast_config(monkeypatch):
    from fit import config

    defaults = config.FitConfig.__init__.__defaults__
    names = [f for f in config.FitConfig.__dataclass_fields__]
    monkeypatch.setattr(config.FitConfig.__init__, "__defaults__",
                        tuple(FAST.get(n, d) for n, d in zip(names, defaults)))


def _layout(arrays, name, labels, ids):
    return MarkerLayout(name, tuple(labels), np.asarray(ids, np.int64), np.full(len(ids), 0.0095),
                        ("",) * len(ids), arrays.model_id, arrays.digest)


@pytest.fixture
def lab(tmp_path, fast_config):
    """Two toy models of one topology (A, B), a trial recorded on B, layout files for A and for B."""
    a = load_body_arrays(str(write_smplx_npz(make_toy_smpl_arrays(num_betas=4, seed=0), tmp_path / "A.npz")))
    b = load_body_arrays(str(write_smplx_npz(make_toy_smpl_arrays(num_betas=4, seed=1), tmp_path / "B.npz")))
    assert a.num_vertices == b.num_vertices and a.digest != b.digest
    st = make_synthetic_trial(b, frames=60, noise_m=0.001, seed=11)
    labels, ids = st.trial.labels, st.vertex_ids
    session = tmp_path / "session"
    session.mkdir()
    write_c3d(session / "walk.c3d", st.trial.markers, list(labels), st.trial.rate_hz, subject="Synth")
    return {"tmp": tmp_path, "A": tmp_path / "A.npz", "B": tmp_path / "B.npz", "session": session, "st": st,
            "layout_A": save_layout(_layout(a, "toy-A", labels, (np.asarray(ids) + 7) % a.num_vertices),
                                    tmp_path / "layout-A.json"),
            "layout_B": save_layout(_layout(b, "toy-B", labels, ids), session / "layout-B.json"),
            "store": tmp_path / "store", "arrays_A": a, "arrays_B": b}


def _ingest(lab, *paths) -> str:
    assert cli.main(["ingest", *map(str, paths), "--store", str(lab["store"])]) == 0
    with Store.open(lab["store"]) as s:
        return s.trials()[0].trial_id


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("sportscap: error:") and len(err.splitlines()) == 1, err
    return err


def test_a_layout_file_made_for_another_body_model_is_refused(lab, capsys):
    trial = _ingest(lab, lab["session"] / "walk.c3d")
    capsys.readouterr()
    rc = cli.main(["fit", trial, "--store", str(lab["store"]), "--body-model", str(lab["B"]),
                   "--layout", str(lab["layout_A"])])
    err = _one_line_error(capsys)
    assert rc == 1 and "layout-A.json" in err and "made for body model" in err
    assert lab["arrays_A"].digest[:12] in err and lab["arrays_B"].digest[:12] in err
    assert f"sportscap body layout --body-model {lab['B']}" in err  # the fix, with this model
    with Store.open(lab["store"]) as s:
        assert s.fits() == []  # nothing fitted on the wrong vertices


def test_a_layout_json_without_the_layout_format_is_refused(lab, capsys):
    """The fitter's old plain-JSON reader took {labels, vertex_ids} with no model at all."""
    trial = _ingest(lab, lab["session"] / "walk.c3d")
    capsys.readouterr()
    st = lab["st"]
    plain = lab["tmp"] / "plain.json"
    plain.write_text(json.dumps({"name": "toy", "labels": list(st.trial.labels),
                                 "vertex_ids": [int(v) for v in st.vertex_ids]}))
    assert cli.main(["fit", trial, "--store", str(lab["store"]), "--body-model", str(lab["B"]),
                     "--layout", str(plain)]) == 1
    err = _one_line_error(capsys)
    assert "plain.json" in err and "not a marker layout" in err and "sportscap body layout" in err


def test_a_layout_object_for_another_model_is_refused_in_memory(lab):
    from fit import fit_trials

    lay = _layout(lab["arrays_A"], "toy-A", lab["st"].trial.labels, lab["st"].vertex_ids)
    with pytest.raises(LayoutMismatchError, match="made for body model"):
        fit_trials(lab["arrays_B"], [lab["st"].trial], lay)


def _manifest(session, marker_set):
    (session / "session.toml").write_text(
        'format = "sportscap.session"\nversion = 1\n[session]\nid = "S1"\ndate = "2026-12-13"\nathlete = "A01"\n'
        f'sex = "female"\nsport = "diving"\nmarker_set = "{marker_set}"\n'
        '[[trials]]\nname = "walk"\nfiles = ["walk.c3d"]\n')


def test_the_sessions_marker_set_is_the_default_layout_and_layout_overrides_it(lab, capsys):
    _manifest(lab["session"], "layout-B.json")  # a layout file relative to the session folder
    _ingest(lab, lab["session"])
    capsys.readouterr()
    base = ["--store", str(lab["store"]), "--body-model", str(lab["B"]), "--json"]
    assert cli.main(["fit", "S1", *base]) == 0
    [out] = json.loads(capsys.readouterr().out)
    assert out["status"] == "fitted" and out["summary"]["layout"] == "toy-B"
    assert out["summary"]["layout_source"] == "session marker_set"
    assert out["summary"]["residual_median_mm"] < 5.0
    # --layout wins over the declaration (here: a layout of 20 of the markers, made for B)
    st = lab["st"]
    sub = save_layout(_layout(lab["arrays_B"], "toy-B-20", st.trial.labels[:20], st.vertex_ids[:20]),
                      lab["tmp"] / "sub.json")
    assert cli.main(["fit", "S1", *base, "--layout", str(sub)]) == 0
    [out] = json.loads(capsys.readouterr().out)
    assert out["summary"]["layout"] == "toy-B-20" and out["summary"]["layout_source"] == "--layout"
    assert out["summary"]["markers_in_layout"] == 20
    # the declared layout is checked against the model too
    assert cli.main(["fit", "S1", "--store", str(lab["store"]), "--body-model", str(lab["A"])]) == 1
    err = _one_line_error(capsys)
    assert "the session's marker_set 'layout-B.json'" in err and "made for body model" in err


def test_a_declared_layout_file_gone_at_fit_time_says_so(lab, capsys):
    _manifest(lab["session"], "layout-B.json")
    _ingest(lab, lab["session"])
    lab["layout_B"].unlink()
    capsys.readouterr()
    assert cli.main(["fit", "S1", "--store", str(lab["store"]), "--body-model", str(lab["B"])]) == 1
    err = _one_line_error(capsys)
    assert "layout-B.json" in err and "the session's marker_set" in err and "--layout" in err


def test_best_match_only_for_files_without_a_declared_marker_set(caplog):
    from fit.pipeline import LAYOUT_FROM_LABELS, LAYOUT_FROM_OPTION, LAYOUT_FROM_SESSION, session_layout

    model = load_body_arrays("default")
    pig_only = ["LFHD", "RFHD", "LASI", "RASI", "LKNE", "LANK", "LTHI", "LTIB", "RTHI", "RTIB"]
    spec, source = session_layout(None, None, None, pig_only, model)
    assert (spec.name, source) == ("plug-in-gait-39", LAYOUT_FROM_LABELS)
    spec, source = session_layout(None, "cmu-41", None, pig_only, model)  # declared: not the best match
    assert (spec.name, source) == ("cmu-41", LAYOUT_FROM_SESSION)
    assert "covers 8 of the trial's markers; plug-in-gait-39 would cover 10" in caplog.text  # said, not switched
    caplog.clear()
    session_layout(None, "plug-in-gait-39", None, pig_only, model)
    assert "would cover" not in caplog.text
    spec, source = session_layout("cmu-41", "plug-in-gait-39", None, pig_only, model)
    assert (spec.name, source) == ("cmu-41", LAYOUT_FROM_OPTION)


def test_the_layout_digest_in_fit_records_keeps_its_value_so_stored_fits_stay_unchanged(lab):
    """Every stored fit's config hash includes the layout digest: a new formula would re-fit every store."""
    from body.markers import load_layout
    from fit import fit_store

    trial = _ingest(lab, lab["session"] / "walk.c3d")
    (first,) = fit_store(lab["store"], trial, layout=str(lab["layout_B"]), model=lab["arrays_B"])
    with Store.open(lab["store"]) as s:
        record = s.fit(first.fit_id).config
    assert record["layout_digest"] == "c190e59312603ec7"  # what LayoutSpec.digest() gave before issue 17
    again = load_layout(lab["layout_B"])  # re-resolved, passed as an object this time
    (second,) = fit_store(lab["store"], trial, layout=again, model=lab["arrays_B"])
    assert (second.status, second.fit_id) == ("unchanged", first.fit_id)
