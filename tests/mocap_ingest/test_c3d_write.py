"""write_c3d: round trips through read_trial, residual -1 where missing, rate and scale always set."""
from __future__ import annotations

import numpy as np
import pytest

from c3d_cases import LABELS, long_events_file, standing_body
from core.errors import UserInputError
from mocap_ingest.c3d_read import read_trial, read_trials
from mocap_ingest.c3d_write import POINT_SCALE, write_c3d
from mocap_ingest.trial import Event


@pytest.mark.parametrize("units,up", [("mm", "Z"), ("m", "+Y"), ("cm", "-X")])
def test_round_trip_units_axis_missing(tmp_path, units, up):
    m = standing_body(80, seed=1)
    m[10:20, 3] = np.nan          # a gap
    m[:, 5] = np.nan              # a never-visible marker
    ghosts = standing_body(80, seed=2)[:, :2] + 0.3
    ghosts[5, 0] = np.nan
    p = write_c3d(tmp_path / "t.c3d", m, LABELS, 120.0, subject="Athlete01", units=units, up_axis=up,
                  unlabeled=ghosts, first_frame=4)
    t = read_trial(p, safe=False)
    assert t.subject == "Athlete01" and t.rate_hz == 120.0 and t.first_frame == 4
    assert t.labels == tuple(LABELS) and t.raw_labels[0] == "Athlete01:LFHD"
    assert t.units_found == units and t.up_axis_found == ("+" + up if len(up) == 1 else up)
    np.testing.assert_array_equal(t.missing, ~np.isfinite(m).all(axis=2))
    np.testing.assert_allclose(t.markers[~t.missing], m[~t.missing], atol=2e-6 if units == "m" else 2e-5)
    assert np.isnan(t.markers[t.missing]).all()
    assert t.unlabeled.shape == (80, 2, 3) and t.unlabeled_labels == ("*0", "*1")
    assert np.isnan(t.unlabeled[5, 0]).all()
    np.testing.assert_allclose(t.unlabeled[~np.isnan(t.unlabeled)], ghosts[~np.isnan(ghosts)], atol=2e-5)


def test_missing_samples_have_residual_minus_one_and_scale_keeps_precision(tmp_path):
    import ezc3d

    m = standing_body(30)
    m[3, 2] = np.nan
    res = np.full((30, len(LABELS)), 0.37e-3)  # 0.37 mm
    p = write_c3d(tmp_path / "r.c3d", m, LABELS, 50.0, residuals=res)
    c = ezc3d.c3d(str(p))
    r = c["data"]["meta_points"]["residuals"][0]
    assert r[2, 3] == -1
    assert c["parameters"]["POINT"]["SCALE"]["value"][0] == pytest.approx(POINT_SCALE)
    assert c["parameters"]["POINT"]["RATE"]["value"][0] == 50.0
    np.testing.assert_allclose(np.delete(r.ravel(), 2 * 30 + 3), 0.37, atol=0.006)  # mm, 0.01 mm steps
    t = read_trial(p, safe=False)
    np.testing.assert_allclose(t.residuals[~t.missing], 0.37e-3, atol=6e-6)


def test_events_past_a_minute_land_on_their_frames(tmp_path):
    import ezc3d

    p = long_events_file(tmp_path / "long.c3d")
    times = ezc3d.c3d(str(p))["parameters"]["EVENT"]["TIMES"]["value"]
    assert list(times[0]) == [0.0, 1.0, 1.0]  # minutes
    np.testing.assert_allclose(times[1], [10.0, 1.5, 59.95], atol=1e-4)
    t = read_trial(p)
    assert [(e.label, e.frame) for e in t.events] == [("take-off", 193), ("somersault", 1223), ("entry", 2392)]
    assert [e.context for e in t.events] == ["General", "", "Left"]
    for e in t.events:  # index <-> time on the capture clock
        assert (t.first_frame + e.frame) / t.rate_hz == pytest.approx(e.time_s, abs=0.5 / t.rate_hz)


def test_event_from_frame_only(tmp_path):
    p = write_c3d(tmp_path / "e.c3d", standing_body(100), LABELS, 100.0, first_frame=30,
                  events=[Event("punch", "Right", 42, 0.0)])
    (e,) = read_trial(p, safe=False).events
    assert e.frame == 42 and e.time_s == pytest.approx(0.72, abs=1e-5)


def test_multi_subject_files_give_one_trial_each(tmp_path):
    a = write_c3d(tmp_path / "a.c3d", standing_body(20), LABELS, 100.0, subject="A")
    trials = read_trials(a, safe=False)
    assert [t.subject for t in trials] == ["A"]
    with pytest.raises(UserInputError, match="no subject 'B'"):
        read_trial(a, subject="B", safe=False)


@pytest.mark.parametrize("kwargs,match", [
    ({"rate_hz": 0.0}, "rate_hz must be > 0"),
    ({"rate_hz": float("nan")}, "rate_hz must be > 0"),
    ({"labels": LABELS[:-1]}, "labels"),
    ({"labels": LABELS[:-1] + ["LFHD"]}, "duplicated labels LFHD"),
    ({"units": "inch"}, "units must be"),
    ({"up_axis": "W"}, "unknown up axis"),
])
def test_refuses_bad_arguments_before_ezc3d(tmp_path, kwargs, match):
    args = {"markers": standing_body(10), "labels": LABELS, "rate_hz": 100.0}
    args.update(kwargs)
    with pytest.raises(UserInputError, match=match):
        write_c3d(tmp_path / "bad.c3d", args.pop("markers"), args.pop("labels"), args.pop("rate_hz"), **args)
    assert not list(tmp_path.iterdir())  # nothing written, no temp file left
