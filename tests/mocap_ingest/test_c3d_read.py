"""read_trials on the shared real-world C3D files: units, axis, labels, gaps and events, checked against
the folder's manifest.json; and the reader's rules on synthetic files (model outputs, duplicates, axis)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from c3d_cases import LABELS, rename_label, standing_body, write_simple
from mocap_ingest.axes import detect_up_axis, lab_to_y_up
from mocap_ingest.c3d_read import read_trial, read_trials
from mocap_ingest.c3d_write import write_c3d
from mocap_ingest.errors import C3DFormatError

REFUSED = {  # file -> the reason it must give
    "ezc3d/C3DRotationExample.c3d": "no points (markerless export)",
    "ezc3d/Optotrak.c3d": "truncated: header says 1149 frames",
}


_PARSED: dict = {}  # the shared files are read once per test session, not once per test


@pytest.fixture
def shared(c3d_dir):
    if not _PARSED:
        for e in json.loads((c3d_dir / "manifest.json").read_text()):
            try:
                _PARSED[e["file"]] = (e, read_trials(c3d_dir / e["file"]), None)
            except C3DFormatError as exc:
                _PARSED[e["file"]] = (e, None, str(exc))
    return _PARSED


def test_every_shared_file_ingests_or_is_refused_with_its_reason(shared):
    assert len(shared) == 29
    for name, (e, trials, err) in shared.items():
        if name in REFUSED:
            assert err is not None and REFUSED[name] in err and name in err, (name, err)
            continue
        assert err is None, (name, err)
        for t in trials:
            assert t.num_frames == e["n_frames"], name
            assert t.rate_hz == pytest.approx(e["point_rate"]), name
            assert t.first_frame == e["first_frame"], name
            assert t.units_found == e["units"], name
            assert t.markers.shape == (e["n_frames"], t.num_markers, 3)
            assert t.missing.shape == t.markers.shape[:2]
            assert np.isnan(t.markers[t.missing]).all() and np.isfinite(t.markers[~t.missing]).all()
            assert ("mm -> m" in t.conversions) == (e["units"] == "mm")


def test_optotrak_short_file_can_be_kept_when_asked(c3d_dir):
    t = read_trial(c3d_dir / "ezc3d/Optotrak.c3d", allow_truncated=True)
    assert t.num_frames == 29 and t.unlabeled.shape == (29, 54, 3) and t.num_markers == 0
    assert any("truncated" in w for w in t.warnings)


def test_subjects_from_label_prefixes(shared):
    for name, (e, trials, _) in shared.items():
        if trials is None:
            continue
        want = sorted(p.rstrip(":") for p in e["label_prefixes"])
        got = sorted(t.subject for t in trials if t.subject is not None)
        assert got == want, name
        for t in trials:
            assert all(":" not in x for x in t.labels)


def test_gaps_match_the_manifest(shared):
    # files without model outputs or duplicates: missing share over all points equals the manifest's
    for name in ["numediart/03_rolling.c3d", "ezc3d/BTS.c3d", "c3d_org/sample03_gait-raw.c3d",
                 "kineticstoolkit/kinematics_tennis_serve_nan.c3d", "cmu/135_02.c3d", "c3d_org/sample32_vicon_zerowire.c3d"]:
        e, (t,), _ = shared[name]
        gm = np.isnan(t.unlabeled).any(axis=2)
        share = (t.missing.sum() + gm.sum()) / (t.missing.size + gm.size)
        assert share == pytest.approx(e["missing_share"], abs=0.002), name


def test_unlabeled_points_are_kept_apart(shared):
    for name in ["hdm05/HDM_mm_01-02_03_120.c3d", "c3d_org/sample32_vicon_zerowire.c3d", "pycgm/Movement_trial.c3d",
                 "pycgm/Static_trial.c3d"]:
        e, (t,), _ = shared[name]
        assert t.unlabeled.shape[1] == e["unlabeled_points"], name
        assert all(x.lstrip().startswith("*") for x in t.unlabeled_labels)
        assert not any(x.startswith("*") for x in t.labels)


def test_model_outputs_are_separated(shared):
    for name, (e, trials, _) in shared.items():
        if not trials or not e["model_output_points"]:
            continue
        t = trials[0]
        assert len(t.model_outputs) >= e["model_output_points"], name
        assert not any(x.endswith(("ANGLES", "MOMENT", "POWER", "FORCE")) for x in t.labels), name
    e, (t,), _ = shared["pycgm/Movement_trial.c3d"]
    assert "LKneeAngles" in t.model_outputs and t.model_outputs["LKneeAngles"].shape == (e["n_frames"], 3)
    assert "PELO" in t.model_outputs and "LASI" in t.labels and t.num_markers == 39


def test_up_axis_and_gravity(shared):
    assert shared["c3d_org/sample00_NexGen_test1.c3d"][1][0].up_axis_found == "+Y"
    for name in ["cmu/135_02.c3d", "hdm05/HDM_mm_01-02_03_120.c3d", "pycgm/Movement_trial.c3d", "ezc3d/Qualisys.c3d",
                 "numediart/03_rolling.c3d", "c3d_org/sample32_vicon_zerowire.c3d", "ezc3d/Vicon.c3d",
                 "kineticstoolkit/kinematics_tennis_serve.c3d"]:
        for t in shared[name][1]:
            assert t.up_axis_found == "+Z", (name, t.meta["up_axis_method"])
    for name in ["cmu/135_02.c3d", "c3d_org/sample00_NexGen_test1.c3d", "pycgm/Static_trial.c3d", "ezc3d/BTS.c3d"]:
        (t,) = shared[name][1]
        head = [i for i, x in enumerate(t.labels) if x in ("LFHD", "RFHD", "C7", "THEA")]
        feet = [i for i, x in enumerate(t.labels) if x in ("LHEE", "RHEE", "LTOE", "RTOE", "RHEEL", "LHEEL")]
        if not head:
            head = [t.labels.index("C7")]
        assert np.nanmean(t.markers[:, head, 1]) > np.nanmean(t.markers[:, feet, 1]) + 0.8, name


def test_events_match_the_manifest_and_the_vicon_clock(shared):
    e, (t,), _ = shared["c3d_org/sample00_Vicon_pyCGM2_CGM24_Walking01.c3d"]
    assert len(t.events) == 18
    assert sorted({(x.context, x.label) for x in t.events}) == [
        ("General", "Left-FP"), ("Left", "Foot Off"), ("Left", "Foot Strike"), ("Right", "Foot Off"),
        ("Right", "Foot Strike")]
    for x in t.events:
        assert x.frame == round(x.time_s * 100) - 62 and 0 <= x.frame < t.num_frames
    assert shared["c3d_org/sample32_vicon_zerowire.c3d"][1][0].events[0].frame == 334 - 305
    assert len(shared["ezc3d/Qualisys.c3d"][1][0].events) == 7
    mac = shared["c3d_org/sample00_MAC_Walk1.c3d"][1][0]
    assert sorted(x.label for x in mac.events) == ["LHS", "LHS", "LTO", "LTO", "RHS", "RHS", "RTO", "RTO"]
    assert all(x.context == "" for x in mac.events)  # Cortex: the name sat in CONTEXTS
    assert [x.frame for x in mac.events][:1] == [round(0.5667 * 60)]


def test_duplicated_labels_in_a_real_file(shared):
    (t,) = shared["c3d_org/sample00_MAC_Walk1.c3d"][1]
    assert t.labels.count("RKNE") == 1 and "VMID#2" in t.labels
    assert any("empty copies dropped" in w for w in t.warnings)


def test_up_axis_override(c3d_dir):
    t = read_trial(c3d_dir / "cmu/135_02.c3d", up_axis="Y")
    assert t.up_axis_found == "+Y" and "given" not in " ".join(t.conversions)  # +Y: no rotation recorded
    z = read_trial(c3d_dir / "cmu/135_02.c3d")
    np.testing.assert_allclose(t.markers[:5] @ lab_to_y_up("+Z").T, z.markers[:5], atol=1e-9)


@pytest.mark.parametrize("up", ["+Z", "+Y", "-Y", "+X", "-Z"])
def test_detects_the_up_axis_without_known_labels(tmp_path, up):
    labels = [f"P{i}" for i in range(len(LABELS))]  # no head/foot names: body extent decides
    p = write_c3d(tmp_path / "u.c3d", standing_body(50), labels, 100.0, up_axis=up)
    assert read_trial(p, safe=False).up_axis_found == up


def test_detect_up_axis_uses_head_over_feet():
    pts = standing_body(20) @ lab_to_y_up("+X")  # project Y-up -> a lab with X up
    axis, how = detect_up_axis(pts, LABELS)
    assert axis == "+X" and "head" in how


def test_duplicated_known_label_with_data_is_refused(tmp_path):
    p = write_simple(tmp_path / "d.c3d", labels=LABELS[:-1] + ["LASX"])
    rename_label(p, "LASX", "LASI")
    with pytest.raises(C3DFormatError, match="duplicated labels LASI"):
        read_trial(p, safe=False)


def test_duplicated_unknown_label_is_renamed(tmp_path):
    labels = LABELS[:-2] + ["VMIX", "VMID"]
    p = write_simple(tmp_path / "v.c3d", labels=labels)
    rename_label(p, "VMIX", "VMID")
    t = read_trial(p, safe=False)
    assert "VMID" in t.labels and "VMID#2" in t.labels
    assert any("renamed" in w for w in t.warnings)
