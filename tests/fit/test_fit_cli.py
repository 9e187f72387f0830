"""`sportscap fit` through cli.main: default-run form, idempotency, show, export (toy model, synthetic C3D)."""
from __future__ import annotations

import json

import numpy as np
import pytest

import cli
from body.testing import make_toy_smpl_arrays
from mocap_ingest.c3d_write import write_c3d
from simulate.synthetic_trial import make_synthetic_trial

FAST = {"calib_frames": 10, "calib_iters": 3, "anneal": (1.0, 0.25)}


@pytest.fixture
def fast_config(monkeypatch):
    from fit import config

    defaults = config.FitConfig.__init__.__defaults__
    names = [f for f in config.FitConfig.__dataclass_fields__]
    new = tuple(FAST.get(n, d) for n, d in zip(names, defaults))
    monkeypatch.setattr(config.FitConfig.__init__, "__defaults__", new)


@pytest.fixture
def stored(tmp_path, fast_config):
    model = make_toy_smpl_arrays(num_betas=4)
    npz = tmp_path / "toy.npz"
    np.savez(npz, v_template=model.v_template, shapedirs=model.shapedirs, J_regressor=model.J_regressor,
             weights=model.weights, kintree_table=np.stack([model.parents, np.arange(24)]), f=model.faces)
    st = make_synthetic_trial(model, frames=90, noise_m=0.001, seed=11)
    c3d = tmp_path / "walk.c3d"
    write_c3d(c3d, st.trial.markers, list(st.trial.labels), st.trial.rate_hz, subject="Synth")
    from body.loaders import load_body_arrays
    from body.markers import MarkerLayout, save_layout

    arrays = load_body_arrays(str(npz))  # a layout file names the model it was made for
    layout = save_layout(MarkerLayout("toy", tuple(st.trial.labels), np.asarray(st.vertex_ids, np.int64),
                                      np.full(len(st.vertex_ids), 0.0095), ("",) * len(st.vertex_ids),
                                      arrays.model_id, arrays.digest), tmp_path / "toy-layout.json")
    store = tmp_path / "store"
    assert cli.main(["ingest", str(c3d), "--store", str(store)]) == 0
    from mocap_ingest.store import Store

    with Store.open(store) as s:
        rec = s.trials()[0]
    return {"store": str(store), "npz": str(npz), "layout": str(layout), "trial": rec.trial_id,
            "session": rec.session_id, "tmp": tmp_path}


def test_fit_run_show_export(stored, capsys):
    args = ["--store", stored["store"], "--body-model", stored["npz"], "--layout", stored["layout"]]
    assert cli.main(["fit", stored["trial"], *args]) == 0
    out = capsys.readouterr().out
    assert "fitted" in out
    fit_id = out.split("-> ")[1].split()[0]
    assert cli.main(["fit", "run", stored["trial"], *args]) == 0  # explicit form, same config: nothing recomputed
    assert "unchanged" in capsys.readouterr().out
    assert cli.main(["fit", stored["session"], *args]) == 0  # a session id fits (here: finds) all its trials
    assert f"{stored['trial']}: unchanged -> {fit_id}" in capsys.readouterr().out
    assert cli.main(["fit", "show", fit_id, "--store", stored["store"]]) == 0
    shown = capsys.readouterr().out
    assert "residual_median_mm" in shown and "height_m" in shown and "flagged_markers" in shown
    amass = stored["tmp"] / "fit.npz"
    assert cli.main(["fit", "export", fit_id, "--out", str(amass), "--store", stored["store"],
                     "--body-model", stored["npz"]]) == 0
    with np.load(amass) as d:
        assert d["poses"].shape == (90, 156) and d["trans"].shape == (90, 3)
        assert float(d["mocap_framerate"]) == 120.0 and float(d["mocap_frame_rate"]) == 120.0
        assert {"betas", "gender", "surface_model_type"} <= set(d.files)
    c3d = stored["tmp"] / "virtual.c3d"
    assert cli.main(["fit", "export", fit_id, "--format", "c3d", "--out", str(c3d), "--store", stored["store"],
                     "--body-model", stored["npz"]]) == 0
    from mocap_ingest.c3d_read import read_trial

    back = read_trial(c3d)
    assert back.num_frames == 90 and back.num_markers == len(json.loads(open(stored["layout"]).read())["labels"])


def _warm(monkeypatch):
    """As on a machine whose solver is already compiled: a cold numba cache adds one note line up front (its own test)."""
    from fit import warmup

    monkeypatch.setattr(warmup, "needs_compile", lambda: False)


def test_fit_errors_are_one_line(stored, capsys, monkeypatch):
    _warm(monkeypatch)
    assert cli.main(["fit", "no-such-trial", "--store", stored["store"], "--body-model", stored["npz"],
                     "--layout", stored["layout"]]) == 1
    err = capsys.readouterr().err
    assert err.startswith("sportscap: error:") and "no-such-trial" in err and len(err.strip().splitlines()) == 1
    assert cli.main(["fit", "show", "fit-nope", "--store", stored["store"]]) == 1
    assert cli.main(["fit", "export", "fit-nope", "--out", "x.npz", "--store", stored["store"]]) == 1
    assert cli.main(["fit", "export", "fit-nope", "--format", "bvh", "--out", "x", "--store", stored["store"]]) == 2


def test_fit_shows_stage1_and_stage2_progress_lines(stored, capsys, monkeypatch):
    """Not on a terminal (a log, this test): one line per long step when it starts, the calibration's result
    when it ends."""
    _warm(monkeypatch)
    args = ["--store", stored["store"], "--body-model", stored["npz"], "--layout", stored["layout"]]
    assert cli.main(["fit", stored["trial"], *args]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "calibrating Synth: 1 trial, 90 frames", err
    assert err[1].startswith("calibrated Synth: 1 trial, 10 key frames, residual median ") and err[1].endswith(" s")
    assert err[2] == f"fitting {stored['trial']}: 90 frames"
    assert cli.main(["fit", stored["trial"], *args, "--json"]) == 0  # --json: nothing but the JSON
    assert capsys.readouterr().err == ""


def test_fit_bar_rate_counts_from_the_first_report():
    from commands._common import Rate
    from commands.fit import _frames_info

    now = [100.0]
    rate = Rate(clock=lambda: now[0])
    assert rate(200) is None  # the first report (e.g. after resumed chunks) starts the clock
    now[0] = 102.0
    assert rate(1200) == 500.0
    now[0] = 104.0
    assert _frames_info(1200, 3600, rate(1200)) == "1200/3600 frames, 250 frames/s"
    assert _frames_info(0, 3600, None) == "0/3600 frames"


def test_fit_show_and_export_read_as_plain_text_and_json(stored, capsys):
    import re

    args = ["--store", stored["store"], "--body-model", stored["npz"], "--layout", stored["layout"]]
    assert cli.main(["fit", stored["trial"], *args]) == 0
    fit_id = capsys.readouterr().out.split("-> ")[1].split()[0]
    assert cli.main(["fit", "show", fit_id, "--store", stored["store"]]) == 0
    shown = capsys.readouterr().out
    rows = dict(line.split(None, 1) for line in shown.splitlines())
    assert not re.search(r"[\[\]{}']", shown), shown  # no Python list / dict reprs
    assert not re.search(r"\d\.\d{5,}", shown), shown  # no 16-digit floats
    assert rows["markers_never_seen"] == "none" and "," in rows["betas"]
    assert cli.main(["fit", "show", fit_id, "--store", stored["store"], "--json"]) == 0
    assert isinstance(json.loads(capsys.readouterr().out)["betas"], list)

    amass = stored["tmp"] / "fit.npz"
    assert cli.main(["fit", "export", fit_id, "--out", str(amass), "--store", stored["store"],
                     "--body-model", stored["npz"], "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["path"] == str(amass) and info["format"] == "amass" and info["frames"] == 90
    assert info["rate_hz"] == 120.0 and info["pose_width"] == 156
    c3d = stored["tmp"] / "virtual.c3d"
    assert cli.main(["fit", "export", fit_id, "--out", str(c3d), "--store", stored["store"],
                     "--body-model", stored["npz"]]) == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith(f"wrote {c3d} (C3D, 90 frames at 120 Hz, ") and line.endswith(" virtual markers)")


def test_fit_run_gives_the_library_config_and_has_no_device_option(stop_at, tmp_path, capsys):
    # `fit` restates no FitConfig default; --device (which refused anything but the CPU) is gone
    import fit
    from fit import FitConfig

    seen = stop_at(fit, "fit_store")
    with pytest.raises(stop_at.Stopped):
        cli.main(["fit", "t", "--store", str(tmp_path)])
    assert seen[-1]["cfg"] == FitConfig()
    capsys.readouterr()
    assert cli.main(["fit", "t", "--store", str(tmp_path), "--device", "cpu"]) == 2
    assert "No such option: --device" in capsys.readouterr().err
    assert not hasattr(FitConfig(), "device")


@pytest.mark.parametrize("cold", [True, False])
def test_fit_says_when_the_first_run_compiles_the_solver(stop_at, tmp_path, capsys, monkeypatch, cold):
    # the first fit on a machine compiles for a minute or two before any progress: one line says so up front
    import fit
    from fit import warmup

    monkeypatch.setattr(warmup, "needs_compile", lambda: cold)
    stop_at(fit, "fit_store")
    with pytest.raises(stop_at.Stopped):
        cli.main(["fit", "t", "--store", str(tmp_path)])
    err = capsys.readouterr().err
    assert ("compiling the fitter's solver" in err) is cold


def test_needs_compile_reads_numba_cache_index():
    from fit import compiled_calibrate, warmup

    warmup.warm_up()
    assert warmup.needs_compile() is False   # warm_up compiled (or loaded) every kernel: their index is on disk
    assert compiled_calibrate._system_all in compiled_calibrate.kernels()  # stage 1's kernels are looked for too
