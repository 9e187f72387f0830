"""`sportscap report trial / prior` on the command line: the verdict printed besides the paths, --json."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import cli

FAST = {"calib_frames": 10, "calib_iters": 3, "anneal": (1.0, 0.25)}


@pytest.fixture
def fitted_store(tmp_path, monkeypatch, capsys):
    """A store with one ingested and fitted synthetic trial of the toy body (fast stage 1)."""
    from body.loaders import load_body_arrays
    from body.markers import MarkerLayout, save_layout
    from body.testing import make_toy_smpl_arrays
    from mocap_ingest.c3d_write import write_c3d
    from fit import config
    from simulate.synthetic_trial import make_synthetic_trial

    names = list(config.FitConfig.__dataclass_fields__)
    defaults = tuple(FAST.get(n, d) for n, d in zip(names, config.FitConfig.__init__.__defaults__))
    monkeypatch.setattr(config.FitConfig.__init__, "__defaults__", defaults)
    model = make_toy_smpl_arrays(num_betas=4)
    npz = tmp_path / "toy.npz"
    np.savez(npz, v_template=model.v_template, shapedirs=model.shapedirs, J_regressor=model.J_regressor,
             weights=model.weights, kintree_table=np.stack([model.parents, np.arange(24)]), f=model.faces)
    st = make_synthetic_trial(model, frames=60, noise_m=0.001, seed=11)
    c3d = tmp_path / "walk.c3d"
    write_c3d(c3d, st.trial.markers, list(st.trial.labels), st.trial.rate_hz, subject="Synth")
    arrays = load_body_arrays(str(npz))
    layout = save_layout(MarkerLayout("toy", tuple(st.trial.labels), np.asarray(st.vertex_ids, np.int64),
                                      np.full(len(st.vertex_ids), 0.0095), ("",) * len(st.vertex_ids),
                                      arrays.model_id, arrays.digest), tmp_path / "toy-layout.json")
    store = str(tmp_path / "store")
    assert cli.main(["ingest", str(c3d), "--store", store]) == 0
    capsys.readouterr()
    from mocap_ingest.store import Store

    with Store.open(store) as s:
        trial_id = s.trials()[0].trial_id
    assert cli.main(["fit", trial_id, "--store", store, "--body-model", str(npz), "--layout", str(layout),
                     "--json"]) == 0
    fit_id = json.loads(capsys.readouterr().out)[0]["fit_id"]
    return {"store": store, "npz": str(npz), "fit_id": fit_id, "trial": trial_id, "tmp": tmp_path}


def test_report_trial_prints_the_verdict_and_the_paths(fitted_store, capsys):
    s = fitted_store
    out = s["tmp"] / "rep"
    args = ["report", "trial", s["fit_id"], "--store", s["store"], "--body-model", s["npz"], "--out", str(out),
            "--video-frames", "0"]
    assert cli.main(args) == 0
    cap = capsys.readouterr()
    lines = cap.out.splitlines()
    assert lines[0].split(":")[0] in ("verdict OK", "verdict check", "verdict redo"), lines
    assert lines[-1].startswith(f"wrote {out / 'index.html'} (") and "images" in lines[-1]
    assert all(line.startswith("  ") and line.split(":")[0].strip() in ("note", "check", "redo")
               for line in lines[1:-1]), lines
    assert cap.err == f"rendering the report of {s['fit_id']}\n"  # one progress line when not on a terminal

    assert cli.main(args + ["--json"]) == 0
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    assert cap.err == "" and doc["html"] == str(out / "index.html") and doc["video"] is None
    assert doc["images"] and all(Path(p).is_file() for p in doc["images"])
    assert doc["verdict"]["level"] in ("OK", "check", "redo") and lines[0] == f"verdict {doc['verdict']['headline']}"
    assert all(set(f) == {"level", "what", "todo"} for f in doc["verdict"]["findings"])
    # the contact sheet's frames, the ones picked for a reason saying why (the rest fill the sheet evenly)
    assert all(isinstance(k["frame"], int) for k in doc["key_frames"]) and doc["key_frames"][0]["reasons"]


def test_report_prior_json_lists_the_files(tmp_path, capsys):
    from body.testing import make_toy_smpl_arrays
    from priors.artifact import write_artifact
    from priors.build import BuildConfig, build_prior
    from priors.synthetic import make_synthetic_sequences
    from priors.taxonomy import load_taxonomy

    model = make_toy_smpl_arrays()
    npz = tmp_path / "toy.npz"
    np.savez(npz, v_template=model.v_template, shapedirs=model.shapedirs, J_regressor=model.J_regressor,
             weights=model.weights, kintree_table=np.stack([model.parents, np.arange(24)]), f=model.faces)
    seqs = make_synthetic_sequences(n_athletes=3, trials_per_athlete=1, frames_per_segment=30, seed=1)
    art = build_prior(seqs, load_taxonomy("diving"), BuildConfig("diving", "1.0.0"), model,
                      created_utc="2026-01-01T00:00:00Z").artifact
    h5 = tmp_path / "prior.h5"
    write_artifact(art, h5)
    out = tmp_path / "rep"
    assert cli.main(["report", "prior", str(h5), "--body-model", str(npz), "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["html"] == str(out / "index.html") and len(doc["images"]) >= 3
    assert cli.main(["report", "prior", str(h5), "--body-model", str(npz), "--out", str(out)]) == 0
    assert capsys.readouterr().out == f"wrote {out / 'index.html'} ({len(doc['images'])} images)\n"


def test_video_caption_says_every_3rd_frame(fitted_store, capsys):
    s = fitted_store
    out = s["tmp"] / "rep-video"
    assert cli.main(["report", "trial", s["trial"], "--store", s["store"], "--body-model", s["npz"], "--out",
                     str(out), "--video-frames", "20"]) == 0
    assert ", 1 video)" in capsys.readouterr().out
    html = (out / "index.html").read_text()
    assert "20 frames of the trial, every 3rd frame" in html and "3th" not in html  # 60 frames / 20


def test_report_trial_passes_only_what_was_given(stop_at, tmp_path):
    # `report trial` restates no --video-frames default: report_trial's own applies (the help states it)
    import inspect

    import pytest

    import cli
    import commands.report as cmd
    import reports.actions as actions

    real = actions.report_trial
    seen = stop_at(actions, "report_trial")
    with pytest.raises(stop_at.Stopped):
        cli.main(["report", "trial", "f", "--store", str(tmp_path), "--json"])
    assert "video_frames" not in seen[-1]
    with pytest.raises(stop_at.Stopped):
        cli.main(["report", "trial", "f", "--store", str(tmp_path), "--json", "--video-frames", "0"])
    assert seen[-1]["video_frames"] == 0
    assert f"the library's {inspect.signature(real).parameters['video_frames'].default})" in inspect.getsource(cmd)
