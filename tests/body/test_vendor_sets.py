"""Cortex (Helen Hayes), Qualisys and Xsens full-body labels: aliases, the full-body-57 layout that holds
their markers, and the per-trial list of body parts no marker constrains."""
from __future__ import annotations

import numpy as np
import pytest

from body import load_body_arrays
from body.markers import best_layout_for, canonical_label, load_layout
from body.markers.rules import unconstrained_parts
from mocap_ingest.c3d_read import read_trials


@pytest.fixture(scope="module")
def placed():
    arrays = load_body_arrays("default")
    lay = load_layout("full-body-57")
    return dict(zip(lay.labels, arrays.v_template[lay.vertex_ids]))


def test_new_markers_sit_where_their_anatomy_says(placed):
    P = placed
    for side, sign in (("L", 1), ("R", -1)):
        for lat, med in (("KNE", "KNEM"), ("ANK", "ANKM")):
            # medial copies lie nearer the midline, 5-13 cm from the lateral marker
            assert sign * P[side + med][0] < sign * P[side + lat][0]
            assert 0.05 < np.linalg.norm(P[side + lat] - P[side + med]) < 0.13, side + med
        assert P[side + "ELBM"][1] < P[side + "ELB"][1]  # T-pose: lateral side up, medial down
        assert P[side + "WRI"][1] > max(P[side + "WRA"][1], P[side + "WRB"][1])  # dorsum of the wrist
    assert P["HDTOP"][1] > max(P["HDFRONT"][1], P["HDBACK"][1], P["LFHD"][1])
    assert P["HDFRONT"][2] > P["LFHD"][2] > P["LBHD"][2] > P["HDBACK"][2]
    assert abs(P["SACR"][0]) < 0.03 and P["SACR"][2] < P["LASI"][2]


@pytest.mark.parametrize("raw,canon", [("THEA", "HDTOP"), ("FHEA", "HDFRONT"), ("RHEA", "HDBACK"), ("RWRI", "RWRI"),
                                       ("L_HDF", "LFHD"), ("R_HDB", "RBHD"), ("L_UHE", "LWRB"), ("R_FME", "RKNEM"),
                                       ("pTopOfHead", "HDTOP"), ("pLeftMedMalleolus", "LANKM"), ("R.TO", "RTOE")])
def test_vendor_aliases(raw, canon):
    assert canonical_label(raw) == canon


@pytest.mark.parametrize("rel,matched,free", [
    ("c3d_org/sample00_MAC_Walk1.c3d", 25, ("left hand", "right hand")),   # was 18: head and wrists unknown
    ("ezc3d/Qualisys.c3d", 36, ()),
    ("c3d_org/sample34_Xsens_Basketball.c3d", 34, ()),
])
def test_vendor_full_body_files_constrain_head_and_forearms(c3d_dir, rel, matched, free):
    (t,) = read_trials(c3d_dir / rel)
    name, got, _ = best_layout_for(t.labels)
    assert name == "full-body-57" and len(got) == matched
    assert unconstrained_parts(got) == free
    for part in ("head", "left forearm", "right forearm"):
        assert part not in unconstrained_parts(got)
    said = [w for w in t.warnings if w.startswith("no known marker on:")]
    assert said == ([f"no known marker on: {', '.join(free)}"] if free else [])


def test_plug_in_gait_and_cmu_files_keep_their_layouts(c3d_dir):
    for rel, want in (("cmu/135_02.c3d", "cmu-41"), ("kineticstoolkit/kinematics_tennis_serve.c3d", "plug-in-gait-39")):
        (t,) = read_trials(c3d_dir / rel)
        assert best_layout_for(t.labels)[0] == want and not [w for w in t.warnings if "no known marker" in w]
