"""The `sportscap capture` commands end to end (in-process): calibrate, record with a box, align, errors."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

import cli
from capture.boxsim import PtyBox
from capture.calibration import CameraModel


def test_calibrate_command(tmp_path, capsys, pinhole_board_views):
    spec, K, views = pinhole_board_views
    folder = tmp_path / "views"
    folder.mkdir()
    for i, img in enumerate(views[:10]):
        cv2.imwrite(str(folder / f"v{i:02d}.png"), img)
    out = tmp_path / "camera.json"
    assert cli.main(["capture", "calibrate", str(folder), "--board", str(spec), "--out", str(out), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["rms_px"] < 0.5 and res["n_views"] == 10
    cam = CameraModel.load(out)
    assert abs(cam.K[0, 0] - K[0, 0]) < 6
    # Refused over the limit: one-line error, exit 1, nothing written.
    assert cli.main(["capture", "calibrate", str(folder), "--board", str(spec), "--out", str(tmp_path / "no.json"),
                     "--max-rms", "0.001"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("sportscap: error:") and "over the 0.001 px limit" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "no.json").exists()
    assert cli.main(["capture", "calibrate", str(folder), "--board", "7x5", "--out", str(out)]) == 2
    assert cli.main(["capture", "calibrate", str(tmp_path / "none"), "--board", str(spec), "--out", str(out)]) == 1


def test_record_with_box_then_align(tmp_path, capsys):
    video = tmp_path / "in.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 60.0, (64, 48))
    for i in range(30):
        w.write(np.full((48, 64, 3), i * 8, np.uint8))
    w.release()
    session = tmp_path / "session"
    with PtyBox(rate_hz=120, drift_ppm=100) as sim:
        assert cli.main(["capture", "record", "--camera", str(video), "--session", str(session), "--box", sim.port,
                         "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    # No frame is lost. A host stall in the last frames looks like a drop to the stamps (nothing comes after
    # it to catch up), so only gaps before the tail count.
    assert res["frames"] == 30 and res["box"]["pulses"] > 0
    assert not [g for g in res["dropped"]["gaps"] if g[0] < 25], res["dropped"]
    assert cli.main(["capture", "align", str(session), "--json"]) == 0
    al = json.loads(capsys.readouterr().out)
    assert al["frames_in_capture"] == 30 and abs(al["pulse_rate_hz"] - 120) < 0.01
    lo, hi = al["mocap_frames"]
    # The span the stamps cover, in 120 Hz mocap frames of the (100 ppm fast) box: ~58 on an idle host
    # (29 periods at 60 fps); on a busy one a late last grab adds some, so compare with the stamps, not 58.
    host = np.loadtxt(session / "frames.csv", delimiter=",", skiprows=1)[:, 1]
    assert abs((hi - lo) - (host[-1] - host[0]) * 120 * (1 + 100e-6)) < 0.5
    # A second recording into the same session is refused, not overwritten.
    assert cli.main(["capture", "record", "--camera", str(video), "--session", str(session)]) == 1
    assert "already recorded" in capsys.readouterr().err


def test_record_errors_are_one_line(tmp_path, capsys):
    assert cli.main(["capture", "record", "--camera", str(tmp_path / "no.avi"), "--session", str(tmp_path / "s")]) == 1
    assert "video file not found" in capsys.readouterr().err
    video = tmp_path / "in.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (32, 24))
    w.write(np.zeros((24, 32, 3), np.uint8))
    w.release()
    assert cli.main(["capture", "record", "--camera", str(video), "--session", str(tmp_path / "s"),
                     "--box", str(tmp_path / "nobox")]) == 1
    assert "cannot open sync box port" in capsys.readouterr().err


def test_capture_commands_pass_only_what_was_given(monkeypatch, tmp_path):
    # calibrate / align / export-pairs restate no default: the library functions' own apply, and each help
    # text states the library's value (read from the signatures, so the two cannot drift apart)
    import inspect

    import capture.align as align
    import capture.session as session
    import commands.capture as cmd
    import pairs.actions as pairs_actions
    import pairs.export as pairs_export

    class Stop(Exception):
        pass

    seen = {}

    def spy(name):
        def f(*a, **kw):
            seen[name] = kw
            raise Stop
        return f

    def defaults(fn):
        return {k: p.default for k, p in inspect.signature(fn).parameters.items()}

    cal, al, exp = defaults(session.calibrate_camera), defaults(align.align_frames), defaults(pairs_export.export_pairs)
    first_pulse = defaults(pairs_export.export_session)["first_pulse"]
    for name, mod, attr in (("cal", session, "calibrate_camera"), ("al", align, "align_session"),
                            ("exp", pairs_actions, "export_from_store")):
        monkeypatch.setattr(mod, attr, spy(name))
    for args in (["calibrate", str(tmp_path), "--board", "7x5:0.04:0.03:DICT_5X5_100", "--out", str(tmp_path / "c")],
                 ["align", str(tmp_path)], ["export-pairs", str(tmp_path), "--out", str(tmp_path / "o"), "--fit", "f"]):
        with pytest.raises(Stop):
            cli.main(["capture", *args])
    assert seen["cal"] == {"world_points": None}
    assert seen["al"] == {}
    assert seen["exp"]["crop_size"] is None and seen["exp"]["every"] is None and seen["exp"]["first_pulse"] is None
    with pytest.raises(Stop):
        cli.main(["capture", "align", str(tmp_path), "--first-pulse", "0", "--mocap-frames-per-pulse", "2"])
    assert seen["al"] == {"first_pulse": 0, "mocap_frames_per_pulse": 2}
    src = inspect.getsource(cmd)
    for v in (cal["max_rms_px"], cal["step"], al["first_pulse"], al["mocap_frames_per_pulse"], exp["crop_size"],
              exp["every"], first_pulse):
        assert f"the library's {v})" in src, v
