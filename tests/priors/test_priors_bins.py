"""Sub-motion labels (precedence, events, unknown labels), the quality gate, stride, mirroring, athlete split."""
from __future__ import annotations

import numpy as np
import pytest

from mocap_ingest.trial import Event
from priors.bins import BinningConfig, GateConfig, bin_sequences, label_frames, quality_gate, split_held_out
from priors.errors import TaxonomyError
from mocap_ingest.errors import AnnotationError
from body.mirror import mirror_permutation, mirror_rotvecs
from priors.sources import make_sequence
from mocap_ingest.annotation import Interval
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


def test_annotation_intervals_label_frames(diving):
    """The file parser's tests: tests/mocap_ingest/test_annotation.py; here what binning makes of intervals."""
    iv = (Interval(0, 9, "Take Off"), Interval(10, 19, "tuck"))
    assert set(names(label_frames(seq(T=20, intervals=iv), diving), diving)[10:]) == {"somersault"}  # alias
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
    m = mirror_rotvecs(p)
    np.testing.assert_array_equal(mirror_rotvecs(m), p)
    np.testing.assert_array_equal(m[:, 2], p[:, 1] * [1, -1, -1])  # right_hip <- mirrored left_hip
    np.testing.assert_array_equal(m[:, 0], p[:, 0] * [1, -1, -1])  # pelvis stays, reflected


def test_mirror_matches_reflected_joints(toy_body):
    """Posing the mirrored rotations equals reflecting the posed joints (x -> -x) with sides swapped."""
    from body.testing import TOY_JOINTS
    from priors.representations import JointModel

    if not np.allclose(TOY_JOINTS[mirror_permutation()] * [-1, 1, 1], TOY_JOINTS, atol=0.03):
        pytest.skip("toy model is not left/right symmetric")
    jm = JointModel(toy_body)
    jm.rest = (jm.rest + jm.rest[mirror_permutation()] * [-1, 1, 1]) / 2  # exactly symmetric skeleton
    p = np.random.default_rng(1).normal(0, 0.5, (5, 24, 3))
    j = jm.joints(p)
    jmir = jm.joints(mirror_rotvecs(p))
    np.testing.assert_allclose(jmir, j[:, mirror_permutation()] * [-1, 1, 1], atol=1e-12)


def test_split_held_out_is_deterministic():
    names_ = [f"A{i}" for i in range(8)]
    train, held = split_held_out(names_)
    assert len(held) == 2 and set(train) | set(held) == set(names_) and not set(train) & set(held)
    assert split_held_out(list(reversed(names_))) == (train, held)
    assert split_held_out(["solo"]) == (("solo",), ())
    assert split_held_out(names_, held_out=("A3",))[1] == ("A3",)


# ------------------------------------------------------------------------------------------ event rules

def runs(fl, tax):
    """[(label or None, first frame, last frame)] of consecutive equal labels."""
    out = []
    for i, name in enumerate(names(fl, tax)):
        if not out or out[-1][0] != name:
            out.append([name, i, i])
        out[-1][2] = i
    return [tuple(r) for r in out]


def test_cortex_jump_events_map_to_their_intervals(tmp_path):
    """A Motion Analysis Cortex jump: Start / Take-Off / Landing / End events with empty LABELS and the name in
    CONTEXTS, read from the C3D as ingest reads it. Before the taxonomy stated a rule, Start..Take-Off was
    dropped and the landing ran past End to the file's end (50 frames mislabelled)."""
    from mocap_ingest.c3d_read import read_trial
    from mocap_ingest.c3d_write import write_c3d
    from mocap_ingest.trial import Event

    T = 300
    labels = ["LFHD", "RFHD", "C7", "LASI", "RASI", "LKNE", "RKNE", "LANK", "RANK"]
    stand = np.array([[-.08, 1.70, .05], [.08, 1.70, .05], [0, 1.45, -.1], [-.12, .95, .1], [.12, .95, .1],
                      [-.1, .5, .05], [.1, .5, .05], [-.1, .08, 0], [.1, .08, 0]])
    lift = np.r_[np.zeros(100), 0.4 * np.sin(np.linspace(0, np.pi, 80)), np.zeros(120)]
    markers = stand[None] + np.stack([np.zeros(T), lift, np.zeros(T)], 1)[:, None]
    events = [Event("", name, f, f / 100) for name, f in (("Start", 20), ("Take-Off", 100), ("Landing", 180),
                                                             ("End", 250))]
    write_c3d(tmp_path / "jump.c3d", markers, labels, 100.0, events=events)
    trial = read_trial(tmp_path / "jump.c3d")
    assert [(e.label, e.frame) for e in trial.events] == [("Start", 20), ("Take-Off", 100), ("Landing", 180),
                                                          ("End", 250)]
    gym = load_taxonomy("gymnastics")
    s = seq(T=T, events=trial.events)
    fl = label_frames(s, gym)
    assert runs(fl, gym) == [(None, 0, 19), ("run", 20, 99), ("flight", 100, 179), ("landing", 180, 249),
                             (None, 250, 299)]
    _, rep = bin_sequences([s], gym)
    assert rep.dropped["unlabeled"] == 20 + 50 and rep.ignored_events == {}
    dive = load_taxonomy("diving")  # End closes the entry there too
    d = seq(T=T, events=tuple(Event(n, "", f, 0) for n, f in (("Entry", 200), ("End", 250))))
    assert runs(label_frames(d, dive), dive) == [(None, 0, 199), ("entry", 200, 249), (None, 250, 299)]


def _doc_example() -> str:
    """The vault taxonomy of docs/taxonomy-format.md (the test keeps the documented example true)."""
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "taxonomy-format.md").read_text()
    return doc.split("```toml\n# vault.toml\n", 1)[1].split("```", 1)[0]


def test_event_rules_of_a_taxonomy_file(tmp_path):
    path = tmp_path / "vault.toml"
    path.write_text(_doc_example())
    tax = load_taxonomy(path)
    assert tax.event_rules()["landing"].close == ("end", "stop")

    def lab(*evs, T=100):
        return runs(label_frames(seq(T=T, events=tuple(Event(n, "", f, 0) for n, f in evs)), tax), tax)

    # open ... close, a gap after a close until the next open, the last interval to the trial end
    # the example of docs/taxonomy-format.md
    assert lab(("Start", 10), ("Board", 30), ("Hands", 40), ("Hands Off", 50), ("Landing", 70), ("End", 90)) == [
        (None, 0, 9), ("approach", 10, 29), ("preflight", 30, 39), (None, 40, 49), ("flight", 50, 69),
        ("landing", 70, 89), (None, 90, 99)]
    assert lab(("Start", 10), ("Landing", 70)) == [(None, 0, 9), ("approach", 10, 69), ("landing", 70, 99)]
    # two repetitions; a close and an open at one frame: the close first, so the new interval runs
    assert lab(("Run-Up", 0), ("Stop", 20), ("Start", 20), ("End", 40), ("Run", 60), ("End", 80)) == [
        ("approach", 0, 39), (None, 40, 59), ("approach", 60, 79), (None, 80, 99)]
    # events named after a sub-motion still open it (today's rule); other events are ignored and counted
    fl = label_frames(seq(events=(Event("Flight", "", 5, 0), Event("Foot Strike", "Left", 8, 0),
                                  Event("End", "", 50, 0))), tax)
    assert runs(fl, tax) == [(None, 0, 4), ("flight", 5, 49), (None, 50, 99)]
    assert fl.ignored_events == ("Foot Strike",)
    _, rep = bin_sequences([seq(events=(Event("Flight", "", 5, 0), Event("Foot Strike", "Left", 8, 0)))], tax)
    assert rep.ignored_events == {"Foot Strike": 1}


def test_own_close_event_does_not_reopen_and_pairs_still_work(tmp_path):
    """A close event named after the sub-motion it closes ("take-off" ends take-off) does not reopen it;
    the older [event_pairs] spelling keeps its meaning."""
    path = tmp_path / "t.toml"
    path.write_text('name = "t"\nversion = "1.0.0"\nsubmotions = ["take-off", "air"]\n'
                    '[event_intervals]\n"take-off" = { open = "start", close = "take-off" }\n')
    tax = load_taxonomy(path)
    fl = label_frames(seq(T=50, events=(Event("Start", "", 0, 0), Event("Take Off", "", 20, 0))), tax)
    assert runs(fl, tax) == [("take-off", 0, 19), (None, 20, 49)]
    path.write_text('name = "t"\nversion = "1.0.0"\nsubmotions = ["take-off", "air"]\n'
                    '[event_pairs]\nair = ["leave", "touch"]\n')
    tax = load_taxonomy(path)
    fl = label_frames(seq(T=50, events=(Event("Take_Off", "", 0, 0), Event("Leave", "", 10, 0),
                                        Event("Touch", "", 30, 0))), tax)
    assert runs(fl, tax) == [("take-off", 0, 9), ("air", 10, 29), (None, 30, 49)]


@pytest.mark.parametrize("rules, message", [
    ('a = { open = "x" }\nb = { open = "x" }', "event 'x' opens both 'a' and 'b'"),
    ('a = { opens = "x" }', "unknown key.*opens"),
    ('a = { }', "names no event"),
    ('a = { open = 3 }', "open must be an event name or a list"),
    ('a = "x"', "must be a table"),
    ('c = { open = "x" }', "event rule names 'c', not a sub-motion"),
])
def test_bad_event_rules_are_refused(tmp_path, rules, message):
    path = tmp_path / "bad.toml"
    path.write_text(f'name = "t"\nversion = "1.0.0"\nsubmotions = ["a", "b"]\n[event_intervals]\n{rules}\n')
    with pytest.raises(TaxonomyError, match=message):
        load_taxonomy(path)


def test_a_taxonomy_file_of_the_old_format_keeps_its_labels(tmp_path):
    """gymnastics 1.0.0 as shipped before event rules ([event_pairs] only) labels as it always did."""
    path = tmp_path / "gymnastics-1.0.0.toml"
    path.write_text('name = "gymnastics"\nversion = "1.0.0"\nsubmotions = ["run", "handspring", "flight", "landing"]\n'
                    '[aliases]\napproach = "run"\ngym = "flight"\n[event_pairs]\nflight = ["take-off", "landing"]\n')
    old = load_taxonomy(path)
    ev = (Event("Start", "", 20, 0), Event("Take-Off", "", 100, 0), Event("Landing", "", 180, 0), Event("End", "", 250, 0))
    assert runs(label_frames(seq(T=300, events=ev), old), old) == [(None, 0, 99), ("flight", 100, 179),
                                                                    ("landing", 180, 299)]
    ev = (Event("Approach", "", 0, 0), Event("Take-Off", "", 30, 0), Event("Foot Off", "", 50, 0))
    assert runs(label_frames(seq(events=ev), old), old) == [("run", 0, 29), ("flight", 30, 99)]
