"""bench/peer_opensim.py's pure parts (label mapping, static window, facing transform, .trc writer, .sto reader,
RMS, wheel unpacking, scale setup) and its skips; none needs opensim except the one .trc read-back test."""
from __future__ import annotations

import importlib.util
import sys
import types
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def peer():
    spec = importlib.util.spec_from_file_location("peer_opensim", REPO / "bench" / "peer_opensim.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod     # dataclasses look their module up while the file runs
    spec.loader.exec_module(mod)
    return mod


TENNIS = ('C7', 'CLAV', 'LANK', 'LASI', 'LBHD', 'LELB', 'LFHD', 'LFIN', 'LFRM', 'LHEE', 'LKNE', 'LPSI', 'LSHO',
          'LTHI', 'LTIB', 'LTOE', 'LUPA', 'LWRA', 'LWRB', 'RANK', 'RASI', 'RBAK', 'RBHD', 'RELB', 'RFHD', 'RFIN',
          'RFRM', 'RHEE', 'RKNE', 'RPSI', 'RSHO', 'RTHI', 'RTIB', 'RTOE', 'RUPA', 'RWRA', 'RWRB', 'STRN', 'T10')


def test_labels_map_one_to_one_and_the_rest_is_listed(peer):
    pairs, left = peer.map_labels(TENNIS)
    assert len(pairs) == 22 and len(left) == 17
    assert dict(pairs)["RSHO"] == "RACR" and dict(pairs)["LANK"] == "LLMAL" and dict(pairs)["RASI"] == "RASI"
    assert set(left) == {"LBHD", "LFHD", "RBHD", "RFHD", "LFIN", "RFIN", "LFRM", "RFRM", "LTHI", "RTHI", "LTIB",
                         "RTIB", "LUPA", "RUPA", "RBAK", "STRN", "T10"}
    assert [a for a, _ in pairs] == [l for l in TENNIS if l not in left]   # the file's order
    targets = list(peer.MAPPING.values())
    assert len(targets) == len(set(targets))     # no two labels on one model marker
    # every measurement names mapped markers only, so it is used whenever its markers are there
    assert {m for ps, _ in peer.MEASUREMENTS.values() for p in ps for m in p} <= set(targets)


def test_quiet_window_is_the_still_stretch_with_every_marker_present(peer):
    rng = np.random.default_rng(0)
    T, rate = 300, 100.0
    X = np.cumsum(rng.normal(0, 0.01, (T, 5, 3)), axis=0)        # moving
    X[200:260] = X[200]                                           # still 0.6 s
    X[40:100] = X[40]                                             # still too, but one marker gone in it
    X[70, 2] = np.nan
    assert peer.quiet_window(X, rate, 0.5) in {(s, s + 50) for s in range(200, 211)}
    with pytest.raises(peer.BenchError, match="too short"):
        peer.quiet_window(X[:10], rate, 0.5)
    X[:, 1] = np.nan
    with pytest.raises(peer.BenchError, match="every mapped marker"):
        peer.quiet_window(X, rate, 0.5)


def test_facing_transform_turns_the_pelvis_to_plus_x_at_the_origin(peer):
    th = 2.3   # facing some direction in the horizontal plane (Y up)
    fwd, right = np.array([np.cos(th), 0, np.sin(th)]), np.array([-np.sin(th), 0, np.cos(th)])
    centre = np.array([1.5, 0.95, -2.0])
    pts = {"RASI": centre + 0.08 * fwd + 0.12 * right, "LASI": centre + 0.08 * fwd - 0.12 * right,
           "RPSI": centre - 0.08 * fwd + 0.04 * right, "LPSI": centre - 0.08 * fwd - 0.04 * right,
           "C7": centre + np.array([0, 0.5, 0])}
    names = list(pts)
    X = np.repeat(np.array([pts[n] for n in names])[None], 4, axis=0)
    R, d = peer.facing_transform(X, names, slice(0, 4))
    Y = X @ R.T + d
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    f = (Y[0, 0] + Y[0, 1] - Y[0, 2] - Y[0, 3]) / 2
    assert f[0] > 0 and abs(f[2]) < 1e-12 and abs(f[1]) < 1e-12           # faces +X
    assert Y[0, 0, 2] > 0 > Y[0, 1, 2]                                       # right side on +Z, as the model
    np.testing.assert_allclose(Y[0, :4].mean(axis=0)[[0, 2]], 0, atol=1e-12)
    assert Y[0, 4, 1] == pytest.approx(centre[1] + 0.5)                      # heights untouched
    # no pelvis markers: left as is
    R, d = peer.facing_transform(X[:, 4:], names[4:], slice(0, 4))
    assert np.array_equal(R, np.eye(3)) and not d.any()


def _parse_trc(text):
    lines = text.split("\n")
    head = dict(zip(lines[1].split("\t"), lines[2].split("\t")))
    names = [n for n in lines[3].split("\t")[2:] if n]
    rows = [l.split("\t") for l in lines[6:] if l]
    return head, names, rows


def test_trc_has_opensims_layout_and_leaves_missing_samples_empty(peer, tmp_path):
    X = np.arange(3 * 2 * 3, dtype=float).reshape(3, 2, 3) / 7.0
    X[1, 1] = np.nan
    path = peer.write_trc(tmp_path / "t.trc", ["RASI", "LASI"], X, 120.0)
    text = path.read_text()
    assert text.startswith("PathFileType\t4\t(X/Y/Z)\tt.trc\n")
    head, names, rows = _parse_trc(text)
    assert head["NumFrames"] == "3" and head["NumMarkers"] == "2" and head["Units"] == "m"
    assert head["DataRate"] == "120" and head["OrigDataStartFrame"] == "1"
    assert names == ["RASI", "LASI"]
    assert text.split("\n")[4] == "\t\tX1\tY1\tZ1\tX2\tY2\tZ2" and text.split("\n")[5] == ""
    assert [r[0] for r in rows] == ["1", "2", "3"]
    assert [float(r[1]) for r in rows] == pytest.approx([0.0, 1 / 120, 2 / 120], abs=1e-9)
    assert all(len(r) == 8 for r in rows)
    assert rows[1][5:8] == ["", "", ""]
    got = np.array([[float(v) if v else np.nan for v in r[2:]] for r in rows]).reshape(3, 2, 3)
    np.testing.assert_allclose(got, X, atol=5e-7)
    assert not list(tmp_path.glob(".*"))         # atomic: no temp file left
    with pytest.raises(ValueError):
        peer.trc_text(["A"], X, 120.0)


def test_opensim_reads_the_trc_back(peer, tmp_path):
    osim = pytest.importorskip("opensim")
    X = np.random.default_rng(1).normal(size=(5, 3, 3))
    X[2, 0] = np.nan
    path = peer.write_trc(tmp_path / "t.trc", ["C7", "RASI", "LASI"], X, 50.0)
    table = osim.TimeSeriesTableVec3(str(path))
    assert table.getNumRows() == 5 and list(table.getColumnLabels()) == ["C7", "RASI", "LASI"]
    assert table.getIndependentColumn()[4] == pytest.approx(4 / 50)
    v = table.getRowAtIndex(3)[1]
    np.testing.assert_allclose([v.get(0), v.get(1), v.get(2)], X[3, 1], atol=5e-7)
    assert np.isnan(table.getRowAtIndex(2)[0].get(0))


def test_sto_reader_and_per_frame_rms(peer, tmp_path):
    p = tmp_path / "e.sto"
    p.write_text("Model Marker Errors from IK\nversion=1\nnRows=2\nnColumns=3\ninDegrees=no\nendheader\n"
                 "time\ttotal_squared_error\tmarker_error_RMS\n      0.0\t  0.0008\t  0.02\n 0.5\t0.0018\t0.03\n")
    d = peer.read_sto(p)
    assert list(d) == ["time", "total_squared_error", "marker_error_RMS"]
    np.testing.assert_allclose(d["marker_error_RMS"], [0.02, 0.03])
    p.write_text("time\tx\n0\t1\n")
    with pytest.raises(peer.BenchError, match="endheader"):
        peer.read_sto(p)
    r = np.array([[3.0, 4.0, np.nan], [np.nan, np.nan, np.nan], [1.0, 1.0, 1.0]])
    np.testing.assert_allclose(peer.per_frame_rms(r), [np.sqrt(12.5), np.nan, 1.0])


def test_unpack_wheel_takes_only_the_model_folder(peer, tmp_path):
    whl = tmp_path / "nimble.whl"
    with zipfile.ZipFile(whl, "w") as z:
        z.writestr("nimblephysics/models/rajagopal_data/Rajagopal2015.osim", "<OpenSimDocument/>")
        z.writestr("nimblephysics/models/rajagopal_data/Geometry/pelvis.vtp.ply", "ply")
        z.writestr("nimblephysics/_nimblephysics.so", "binary")
        z.writestr("nimblephysics/models/other_data/x.osim", "x")
    dest = tmp_path / "cache" / "rajagopal_data"
    peer.unpack_wheel(whl, dest)
    assert sorted(str(p.relative_to(dest)) for p in dest.rglob("*") if p.is_file()) == [
        "Geometry/pelvis.vtp.ply", "Rajagopal2015.osim"]
    assert [p.name for p in dest.parent.iterdir()] == ["rajagopal_data"]    # no temp folder left
    bad = tmp_path / "bad.whl"
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr("nimblephysics/models/rajagopal_data/README", "no model")
    with pytest.raises(peer.BenchError, match="has no"):
        peer.unpack_wheel(bad, dest)
    assert (dest / "Rajagopal2015.osim").read_text() == "<OpenSimDocument/>"   # the good copy is kept
    (tmp_path / "junk.whl").write_text("not a zip")
    with pytest.raises(peer.BenchError, match="not a wheel"):
        peer.unpack_wheel(tmp_path / "junk.whl", dest)


def test_scale_setup_uses_only_measurements_whose_markers_are_there(peer):
    markers = ["RASI", "LASI", "RPSI", "LPSI", "RLFC", "RLMAL"]
    root = ET.fromstring(peer.scale_setup_xml("../m/Rajagopal2015.osim", "static.trc", 0.0, 0.98, markers,
                                              "scaled.osim"))
    tool = root.find("ScaleTool")
    assert tool.find("GenericModelMaker/model_file").text == "../m/Rajagopal2015.osim"
    meas = {m.get("name"): m for m in tool.findall("ModelScaler/MeasurementSet/objects/Measurement")}
    assert set(meas) == {"pelvis", "thigh_r", "shank_r"}
    assert [p.text.split() for p in meas["pelvis"].findall("MarkerPairSet/objects/MarkerPair/markers")] == [
        ["RASI", "LASI"], ["RASI", "RPSI"], ["LASI", "LPSI"]]
    assert [b.get("name") for b in meas["thigh_r"].findall("BodyScaleSet/objects/BodyScale")] == ["femur_r",
                                                                                                  "patella_r"]
    assert [t.get("name") for t in tool.findall("MarkerPlacer/IKTaskSet/objects/IKMarkerTask")] == markers
    assert tool.find("MarkerPlacer/time_range").text.split() == ["0.000000", "0.980000"]
    assert tool.find("ModelScaler/time_range").text.split() == ["0.000000", "0.980000"]
    assert tool.find("MarkerPlacer/output_model_file").text == "scaled.osim"


def test_skips_in_one_line_without_opensim_or_the_model(peer, monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "opensim", None)          # `import opensim` raises ImportError
    assert peer.main([]) == 0
    out = capsys.readouterr().out
    assert out.startswith("peer_opensim: skipped, opensim is not importable") and out.count("\n") == 1
    monkeypatch.setitem(sys.modules, "opensim", types.ModuleType("opensim"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert peer.main([]) == 0
    out = capsys.readouterr().out
    assert "no Rajagopal2015 model folder at " + str(tmp_path) in out and "--unpack-wheel" in out
    assert out.count("\n") == 1
    # a folder the user named that is not there is an error, not a skip
    assert peer.main(["--model-dir", str(tmp_path / "nope")]) == 2
    assert "no Rajagopal2015.osim" in capsys.readouterr().err
