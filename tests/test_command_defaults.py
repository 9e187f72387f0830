"""Commands restate no library default (#17 item 9): a bare command passes nothing for the options left out, so
the library's own default applies, and the help text states the library's value (the `stop_at` pattern of the
other command tests)."""
from __future__ import annotations

import inspect
from pathlib import Path
from types import SimpleNamespace

import pytest

import cli


def _defaults(fn) -> dict:
    return {k: p.default for k, p in inspect.signature(fn).parameters.items()}


def test_priors_example_fits_passes_only_what_was_given(stop_at, tmp_path):
    import commands.priors as cmd
    import priors.synthetic as synthetic

    lib = _defaults(synthetic.write_example_fits)
    seen = stop_at(synthetic, "write_example_fits")
    with pytest.raises(stop_at.Stopped):
        cli.main(["priors", "example-fits", "--out", str(tmp_path)])
    assert seen[-1] == {}
    with pytest.raises(stop_at.Stopped):
        cli.main(["priors", "example-fits", "--out", str(tmp_path), "--athletes", "2", "--seed", "0"])
    assert seen[-1] == {"n_athletes": 2, "seed": 0}
    src = inspect.getsource(cmd.example_fits)
    for name in ("n_athletes", "trials_per_athlete", "seed"):
        assert f"the library's {lib[name]})" in src, name


def test_simulate_preview_passes_only_what_was_given(stop_at, monkeypatch, tmp_path):
    import body.loaders
    import commands.simulate as cmd
    import simulate
    import simulate.preview as preview

    lib = _defaults(preview.render_contact_sheet)["per_submotion"]
    monkeypatch.setattr(simulate, "load_truth", lambda path: "truth")
    monkeypatch.setattr(body.loaders, "load_body_model", lambda spec: "model")
    seen = stop_at(preview, "render_contact_sheet")
    with pytest.raises(stop_at.Stopped):
        cli.main(["simulate", "preview", str(tmp_path / "t.truth.npz"), str(tmp_path / "p.png")])
    assert "per_submotion" not in seen[-1]
    with pytest.raises(stop_at.Stopped):
        cli.main(["simulate", "preview", str(tmp_path / "t.truth.npz"), str(tmp_path / "p.png"),
                  "--per-submotion", "5"])
    assert seen[-1]["per_submotion"] == 5
    assert f"the library's {lib})" in inspect.getsource(cmd.preview)


def test_capture_box_probe_and_listen_pass_only_what_was_given(stop_at, tmp_path):
    import capture.actions as actions
    import capture.session as session
    import commands.capture as cmd
    from capture.boxsim import BoxParams, FaultPlan

    probe, rec = _defaults(session.probe_box), _defaults(session.record_session)  # before the fakes go in
    seen = stop_at(actions, "simulate_box")
    with pytest.raises(stop_at.Stopped):
        cli.main(["capture", "simulate-box"])
    assert {k: v for k, v in seen[-1].items() if k != "report"} == dict.fromkeys(
        ("link", "rate_hz", "drift_ppm", "offset_s", "disconnect_at", "disconnect_for_s", "corrupt_every",
         "drop_every"))
    with pytest.raises(stop_at.Stopped):
        cli.main(["capture", "simulate-box", "--disconnect-at", "5", "--disconnect-for", "0.5"])
    assert seen[-1]["disconnect_at"] == 5 and seen[-1]["disconnect_for_s"] == 0.5
    src = inspect.getsource(cmd.simulate_box)
    b, f = BoxParams(), FaultPlan()
    for v in (b.rate_hz, b.drift_ppm, b.offset_s, f.disconnect_for_s, f.corrupt_every, f.drop_every):
        assert f"the library's {v})" in src, v

    seen = stop_at(session, "probe_box")
    with pytest.raises(stop_at.Stopped):
        cli.main(["capture", "probe", "loop://"])
    assert seen[-1] == {"log_path": None}
    assert f"the library's {probe['seconds']})" in inspect.getsource(cmd.probe)

    seen = stop_at(session, "record_session")
    with pytest.raises(stop_at.Stopped):
        cli.main(["capture", "record", "--camera", "0", "--session", str(tmp_path)])
    assert not {"codec", "vicon_path", "follow_timeout_s"} & set(seen[-1])
    src = inspect.getsource(cmd.record)
    assert f"the library's {rec['codec']})" in src and f"the library's {rec['follow_timeout_s']})" in src

    seen = stop_at(actions, "send_vicon")
    with pytest.raises(stop_at.Stopped):
        cli.main(["capture", "vicon", "start", "--name", "T01"])
    assert seen[-1]["to"] is None and seen[-1]["path"] is None and seen[-1]["delay_ms"] is None
    from capture.vicon_udp import DEFAULT_ADDRESS, ViconListener, ViconTrigger

    src = inspect.getsource(cmd.vicon)
    assert f"the library's {DEFAULT_ADDRESS})" in src
    assert f"the library's {_defaults(ViconTrigger.start)['delay_ms']})" in src

    seen = stop_at(actions, "listen_vicon")
    with pytest.raises(stop_at.Stopped):
        cli.main(["capture", "vicon-listen"])
    assert "seconds" not in seen[-1] and "port" not in seen[-1]
    with pytest.raises(stop_at.Stopped):
        cli.main(["capture", "vicon-listen", "--port", "0", "--seconds", "2"])
    assert seen[-1]["seconds"] == 2.0 and seen[-1]["port"] == 0
    src = inspect.getsource(cmd.vicon_listen)
    assert f"the library's {actions.LISTEN_SECONDS})" in src
    assert f"the library's {_defaults(ViconListener.__init__)['port']})" in src


def test_fit_export_passes_only_what_was_given(stop_at, tmp_path):
    import commands.fit as cmd
    import fit.actions as actions
    from fit.export import export_amass

    seen = stop_at(actions, "export")
    with pytest.raises(stop_at.Stopped):
        cli.main(["fit", "export", "f", "--out", str(tmp_path / "f.npz"), "--store", str(tmp_path)])
    assert seen[-1]["pose_width"] is None
    assert f"the library's {_defaults(export_amass)['pose_width']})" in inspect.getsource(cmd.export)


def test_demo_states_the_library_variance(monkeypatch, capsys, tmp_path):
    # the demo's build keeps priors.pca.DEFAULT_VARIANCE: its line says that value, not a copy of it
    import body.loaders.summary as summary
    import pipeline
    import priors.pca

    monkeypatch.setattr(priors.pca, "DEFAULT_VARIANCE", 0.9)
    monkeypatch.setattr(summary, "summarize_body_model", lambda spec: SimpleNamespace(
        model_id="m", vertices=1, joints=1, betas=1, height_m=1.0, licence="l"))
    headline = {"prior_digest": "0" * 16, "prior_status": "published", "trials": 1, "frames_fitted": 1,
                "residual_median_mm": 1.0, "residual_p95_mm": 2.0, "components": {"general": 3},
                "k_for_general_error": {}, "held_out": []}
    monkeypatch.setattr(pipeline, "run_demo", lambda out, say, **kw: SimpleNamespace(
        store=Path("s"), registry=Path("r"), prior="diving@0.1.0", trial_reports=(), prior_report=Path("p"),
        headline=headline, timings_s={}))
    assert cli.main(["demo", "--out", str(tmp_path)]) == 0
    assert "components (90 % variance): general 3" in capsys.readouterr().out
