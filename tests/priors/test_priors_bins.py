"""Sub-motion labels (precedence, events, unknown labels), the quality gate, stride, mirroring, athlete split."""
from __future__ import annotations

import json

import numpy as np
import pytest

from mocap_ingest.trial import Event
from priors.bins import BinningConfig, GateConfig, bin_sequences, label_frames, quality_gate, split_held_out
from priors.errors import AnnotationError, TaxonomyError
from priors.rotations import mirror_poses
from priors.sources import Interval, load_annotation, make_sequence
from priors.taxonomy import load_taxonomy


def seq(T=100, **kw):
    return make_sequence(np.zeros((T, 24, 3)), athlete=kw.pop("athlete", "A"), trial_id="t", **kw)


def names(fl, tax):
    return [tax.submotions[i] if i >= 0 else None for i in fl.labels]


def test_annotation_beats_events_beats_trial_label(diving):
    ev = (Event("Somersault", "General", 10, 0.0),)
    iv = (Interval(0, 49, "twist"), Interval(50, 99, "entry"))
    s_all = seq(events=ev, intervals=iv, trial_label="take-off")
    fl = label_frames(s_all, diving)
    assert fl.source == "annotation" and names(fl, diving)[0] == "twist" and names(fl, diving)[99] == "entry"
    fl = label_frames(seq(events=ev, trial_label="take-off"), diving)
    assert fl.source == "events"
    assert names(fl, diving)[:10] == [None] * 10 and set(names(fl, diving)[10:]) == {"somersault"}
    fl = label_frames(seq(trial_label="Take Off"), diving)
    assert fl.source == "trial" and set(names(fl, diving)) == {"take-off"}
    assert label_frames(seq(), diving).source == "none"
    assert label_frames(seq(), diving, default_label="entry").source == "trial"


def test_events_close_at_next_submotion_and_pairs(diving):
    ev = (Event("Foot Strike", "Left", 5, 0), Event("take_off", "", 0, 0), Event("Twist", "", 40, 0))
    fl = label_frames(seq(events=ev), diving)
    n = names(fl, diving)
    assert set(n[:40]) == {"take-off"} and set(n[40:]) == {"twist"}
    gym = load_taxonomy("gymnastics")  # flight = [take-off, landing]; landing is itself a sub-motion
    ev = (Event("Run", "", 0, 0), Event("Take-Off", "", 30, 0), Event("Landing", "", 70, 0))
    n = names(label_frames(seq(events=ev), gym), gym)
    assert set(n[:30]) == {"run"} and set(n[30:70]) == {"flight"} and set(n[70:]) == {"landing"}


def test_unknown_labels_are_named(diving):
    with pytest.raises(TaxonomyError, match="'backflip'.*'cartwheel'"):
        label_frames(seq(intervals=(Interval(0, 9, "backflip"), Interval(10, 19, "cartwheel"))), diving)
    with pytest.raises(TaxonomyError, match="valid: take-off"):
        label_frames(seq(trial_label="swim"), diving)


def test_annotation_files(tmp_path, diving):
    csv = tmp_path / "a.labels.csv"
    csv.write_text("start_frame,end_frame,label\n0,9,Take Off\n10,19,tuck\n")
    iv, lab = load_annotation(csv)
    assert lab is None and [(i.start, i.end) for i in iv] == [(0, 9), (10, 19)]
    assert set(names(label_frames(seq(T=20, intervals=iv), diving), diving)[10:]) == {"somersault"}  # alias
    js = tmp_path / "b.labels.json"
    js.write_text(json.dumps({"label": "entry"}))
    assert load_annotation(js) == (None, "entry")
    js.write_text(json.dumps([{"start": 0, "end": 10, "label": "a"}, {"start": 5, "end": 12, "label": "b"}]))
    with pytest.raises(AnnotationError, match="overlap"):
        load_annotation(js)
    csv.write_text("begin,label\n0,x\n")
    with pytest.raises(AnnotationError, match="'start' column"):
        load_annotation(csv)
    with pytest.raises(AnnotationError, match="past the last frame"):
        label_frames(seq(T=5, intervals=(Interval(0, 9, "twist"),)), diving)


def test_quality_gate_counts_each_reason():
    T = 10
    poses = np.zeros((T, 24, 3))
    poses[0, 3, 1] = np.nan
    valid = np.ones(T, bool)
    valid[1] = False
    resid = np.full(T, np.nan)
    resid[2], resid[3] = 50.0, 5.0
    outl = np.zeros(T)
    outl[4] = 0.9
    s = make_sequence(poses, athlete="A", trial_id="t", valid=valid, residual_mm=resid, outlier_frac=outl)
    keep, counts = quality_gate(s, GateConfig(max_residual_mm=30, max_outlier_frac=0.5))
    assert counts == {"nan": 1, "invalid": 1, "residual": 1, "outliers": 1}
    assert keep.tolist() == [False, False, False, True, False] + [True] * 5


def test_bin_sequences_report_stride_and_mirror(diving):
    s = seq(T=100, trial_label="twist", valid=np.r_[np.ones(90, bool), np.zeros(10, bool)])
    binned, rep = bin_sequences([s], diving, BinningConfig(stride=3, mirror=True))
    assert len(binned) == 2 and binned[1].mirrored
    assert rep.dropped["invalid"] == 10 and rep.dropped["stride"] == 90 - 30
    assert rep.frames_per_bin["twist"] == 2 * 30 and rep.label_sources == {"trial": 1}


def test_mirroring_is_an_involution_and_swaps_sides():
    rng = np.random.default_rng(0)
    p = rng.normal(size=(7, 24, 3))
    m = mirror_poses(p)
    np.testing.assert_array_equal(mirror_poses(m), p)
    np.testing.assert_array_equal(m[:, 2], p[:, 1] * [1, -1, -1])  # right_hip <- mirrored left_hip
    np.testing.assert_array_equal(m[:, 0], p[:, 0] * [1, -1, -1])  # pelvis stays, reflected


def test_mirror_matches_reflected_joints(toy_body):
    """Posing the mirrored rotations equals reflecting the posed joints (x -> -x) with sides swapped."""
    from body.testing import TOY_JOINTS
    from priors.representations import JointModel
    from priors.rotations import mirror_permutation

    if not np.allclose(TOY_JOINTS[mirror_permutation()] * [-1, 1, 1], TOY_JOINTS, atol=0.03):
        pytest.skip("toy model is not left/right symmetric")
    jm = JointModel(toy_body)
    jm.rest = (jm.rest + jm.rest[mirror_permutation()] * [-1, 1, 1]) / 2  # exactly symmetric skeleton
    p = np.random.default_rng(1).normal(0, 0.5, (5, 24, 3))
    j = jm.joints(p)
    jmir = jm.joints(mirror_poses(p))
    np.testing.assert_allclose(jmir, j[:, mirror_permutation()] * [-1, 1, 1], atol=1e-12)


def test_split_held_out_is_deterministic():
    names_ = [f"A{i}" for i in range(8)]
    train, held = split_held_out(names_)
    assert len(held) == 2 and set(train) | set(held) == set(names_) and not set(train) & set(held)
    assert split_held_out(list(reversed(names_))) == (train, held)
    assert split_held_out(["solo"]) == (("solo",), ())
    assert split_held_out(names_, held_out=("A3",))[1] == ("A3",)
