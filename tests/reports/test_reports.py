"""Reports render real images (right size, not blank, the body visible), say what to do, show the frames that
matter from the body's own front, label their units, and their HTML links resolve."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from body.render import OffscreenRenderer
from body.testing import make_toy_smpl_arrays
from mocap_ingest.trial import Event, Trial
from synthetic_fits import arm_wave, make_fit


def _links_resolve(html: Path) -> list[str]:
    text = html.read_text()
    links = re.findall(r"(?:src|href)='([^']+)'", text)
    assert links, "the page links nothing"
    for rel in links:
        assert (html.parent / rel).is_file(), f"broken link {rel}"
    return links


def _png(path: Path) -> np.ndarray:
    import matplotlib.image as mpimg

    return (mpimg.imread(path)[..., :3] * 255).astype(np.uint8)


@pytest.fixture(scope="module")
def toy():
    return make_toy_smpl_arrays()


@pytest.fixture(scope="module")
def fitted(toy):
    """A 12-frame 'fit' of the toy body waving an arm, one frame unfitted, a short gap and one outlier."""
    valid = np.ones(12, bool)
    valid[5] = False
    outlier = np.zeros((12, 10), bool)
    outlier[8, 1] = True
    return make_fit(toy, arm_wave(), valid=valid, outlier=outlier)


class RecordingRenderer(OffscreenRenderer):
    """Keeps every (view, image) it renders, so a test can look at single contact-sheet pictures."""

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.shots = []

    def render(self, vertices, points=(), view=None, focus=None):
        img = super().render(vertices, points, view, focus)
        self.shots.append((view, img))
        return img


def test_trial_report_images_show_the_body(tmp_path, toy, fitted):
    from reports.trial_report import write_trial_report

    fit, trial = fitted
    rep = write_trial_report(fit, trial, toy, tmp_path, n_frames=3, video_frames=6, size=(180, 240),
                             video_size=(120, 160))
    links = _links_resolve(rep.html)
    assert "fit_turntable.webm" in links and rep.video.stat().st_size > 1000
    sheet = _png(tmp_path / "contact_sheet.png")
    assert sheet.std() > 10, "contact sheet is blank"
    skin = (np.abs(sheet.astype(int) - [217, 185, 155]).sum(axis=2) < 90)  # the mesh colour, shaded
    assert skin.mean() > 0.004, "no mesh pixels"  # a thin T-posed toy body, the camera fitted to its arm span
    heat = _png(tmp_path / "residuals.png")
    assert heat.shape[0] > 200 and heat.shape[1] > 600 and heat.std() > 10


def test_renderer_renders_once_per_image(toy):
    """Adding/removing the point actors made pyvista render the scene 4 times per image."""
    from body.render import PointSet

    v = toy.v_template
    with OffscreenRenderer(toy.faces, window_size=(80, 100)) as r:
        for i in range(5):
            pts = [PointSet(v[:: 50 + i], "blue", 0.01), PointSet(v[:: 70], "red", 0.02, "cross")]
            if i == 3:
                pts = pts[:1]  # fewer point sets than before: the extra actor is hidden, not removed
            r.render(v + 0.001 * i, pts)
        r.resize(60, 90)
        img = r.render(v, [])
        assert r.renders == 6
    assert img.shape == (90, 60, 3)


def test_webm_writer_is_vp8_and_leaves_nothing_on_failure(tmp_path):
    import cv2

    from core.video import VideoWriteError, write_webm

    frames = [np.full((64, 48, 3), 40 * i, np.uint8) for i in range(5)]
    p = write_webm(frames, tmp_path / "clip.webm", 30)
    cap = cv2.VideoCapture(str(p))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 5 and int(cap.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little") == b"VP80"
    with pytest.raises(VideoWriteError, match="no frames"):
        write_webm(iter(()), tmp_path / "empty.webm", 30)

    def broken():
        yield frames[0]
        raise RuntimeError("renderer died")

    with pytest.raises(RuntimeError):
        write_webm(broken(), tmp_path / "half.webm", 30)
    assert sorted(f.name for f in tmp_path.iterdir()) == ["clip.webm"], "a failed write left files"


# --- the verdict -------------------------------------------------------------------------------------------

def _verdict(fit, trial):
    from reports.trial_report import _observed_for
    from reports.verdict import judge_fit

    observed, present = _observed_for(fit, trial)
    return judge_fit(fit, present, np.isfinite(observed).all(axis=2).any(axis=0))


def test_verdict_ok_for_a_clean_fit(toy):
    v = _verdict(*make_fit(toy, arm_wave(40)))
    assert v.level == "OK" and not [f for f in v.findings if f.level != "note"]


def test_verdict_names_each_problem_and_what_to_do(toy):
    T = 60
    valid = np.ones(T, bool)
    valid[20:24] = False            # a hole in the middle
    valid[-3:] = False              # unfitted frames at the end (a diver under water)
    outlier = np.zeros((T, 10), bool)
    outlier[30:40, 2] = True        # M2 swapped for 10 frames
    drift = np.zeros(10)
    drift[4] = 45.0                 # stage 1 slid M4 by 45 mm
    fit, trial = make_fit(toy, arm_wave(T), noise_mm=25.0, valid=valid, outlier=outlier, drift=drift)
    trial.missing[:, trial.labels.index("M7")] = True  # labelled but never seen
    v = _verdict(fit, trial)
    text = " | ".join(f"{f.level}: {f.what} -> {f.todo}" for f in v.findings)
    assert v.level == "check", text
    assert "residual p95" in text
    assert "frames 20-23" in text and "check:" in text.split("frames 20-23")[0].rsplit("|", 1)[-1]
    assert "note:" in text and "57-59" in text
    assert "M2" in text and "30-39" in text and "swap" in text
    assert "M4 45 mm" in text
    assert "never seen" in text and "M7" in text
    assert all(f.todo for f in v.findings)


def test_verdict_redo_for_a_mostly_unfitted_trial(toy):
    T = 50
    valid = np.ones(T, bool)
    valid[10:30] = False
    v = _verdict(*make_fit(toy, arm_wave(T), valid=valid))
    assert v.level == "redo"


def test_report_opens_with_the_verdict(tmp_path, toy, fitted):
    from reports.trial_report import write_trial_report

    fit, trial = fitted
    rep = write_trial_report(fit, trial, toy, tmp_path, n_frames=2, video_frames=0, size=(60, 80))
    html = rep.html.read_text()
    body = html.split("</h1>", 1)[1]
    assert body.lstrip().startswith(f"<div class='verdict {rep.verdict.level}'>")
    assert rep.verdict.level == "check" and "frames 5" in body and "&rarr;" in body


# --- which frames, from where -------------------------------------------------------------------------------

def test_contact_sheet_catches_a_short_flip(tmp_path, toy):
    """An elbow flipping over 9 frames of 120 (like the CMU flip at 510-594 of 5202) falls between evenly
    spaced frames; the sheet must show it, and the trial's event, and the worst-residual frame."""
    from reports.trial_report import write_trial_report

    T = 120
    poses = arm_wave(T) * 0.3
    poses[51:60, 18, 1] = np.linspace(0.0, np.pi, 9)  # left elbow winds half a turn and back
    poses[60:, 18, 1] = 0.0
    fit, trial = make_fit(toy, poses, events=(Event("Foot Strike", "Left", 100, 100 / 60.0),))
    fit.marker_residual_mm[77, 3] = 60.0
    rep = write_trial_report(fit, trial, toy, tmp_path, n_frames=6, video_frames=0, size=(60, 80))
    picked = {k.frame: " / ".join(k.reasons) for k in rep.key_frames}
    assert any(51 <= t <= 60 and "left elbow" in why for t, why in picked.items()), picked
    assert 100 in picked and "Left Foot Strike" in picked[100], picked
    assert 77 in picked and "worst residual" in picked[77], picked
    assert len(picked) == 6


def test_contact_sheet_picks_the_head_lowest_frame(toy):
    from reports.keyframes import body_track, pick_key_frames

    T = 90
    poses = np.zeros((T, 24, 3))
    poses[20:47, 0, 0] = np.linspace(0.0, 2 * np.pi, 27)  # one somersault, upside down at frame 33
    fit, _ = make_fit(toy, poses)
    keys = pick_key_frames(fit, body_track(fit, toy), 4, toy.joint_names)
    assert any(abs(k.frame - 33) <= 1 and any("head lowest" in r for r in k.reasons) for k in keys), keys
    standing, _ = make_fit(toy, np.zeros((T, 24, 3)))
    keys = pick_key_frames(standing, body_track(standing, toy), 4, toy.joint_names)
    assert [r for k in keys for r in k.reasons if "worst" not in r] == [], "a still body has no rotation / head drop"
    frames = [k.frame for k in keys]
    assert T - 1 in frames and min(np.diff(frames)) >= T // 8, f"not spread over the trial: {frames}"


def test_front_view_follows_the_body_not_the_lab(tmp_path, toy, monkeypatch):
    """The body turns 180 deg about the vertical during the trial; a marker 30 cm in front of its chest must be
    in sight in every 'front' picture (from a lab-fixed or first-frame camera it hides behind the body)."""
    from body.kinematics import BodyShape, chain_transforms
    from body.rotations import rotvec_to_rotmat
    from reports import trial_report
    from reports.trial_report import write_trial_report

    monkeypatch.setattr(trial_report, "EXTRA", "#00ff00")  # markers outside the layout drawn pure green here
    T = 12
    poses = np.zeros((T, 24, 3))
    poses[:, 0, 1] = np.linspace(0.0, np.pi, T)  # yaw 0 -> 180 deg
    fit, trial = make_fit(toy, poses, noise_mm=1.0)
    Rw, pw = chain_transforms(rotvec_to_rotmat(poses), np.asarray(toy.parents),
                              BodyShape.from_model(toy, 4).rest_joints(np.zeros(4)))
    chest = pw[:, 9] + fit.trans + np.einsum("tij,j->ti", Rw[:, 0], [0.0, 0.0, 0.3])
    trial = Trial(source="mem", subject="A01", rate_hz=60.0, first_frame=1, labels=trial.labels + ("CHEST",),
                  raw_labels=trial.labels + ("CHEST",), markers=np.concatenate([trial.markers, chest[:, None]], 1),
                  missing=np.zeros((T, len(trial.labels) + 1), bool), residuals=np.zeros((T, len(trial.labels) + 1)),
                  unlabeled=np.zeros((T, 0, 3)), unlabeled_labels=())
    with RecordingRenderer(toy.faces) as r:
        rep = write_trial_report(fit, trial, toy, tmp_path, n_frames=4, video_frames=0, size=(480, 640), renderer=r)
        fronts = [img for _, img in r.shots[: len(rep.key_frames)]]
    assert {k.frame for k in rep.key_frames} >= {0, T - 1}
    c = np.stack(fronts).astype(int)
    green = ((c[..., 1] > 120) & (c[..., 0] < 90) & (c[..., 2] < 90)).sum(axis=(1, 2)).tolist()
    assert min(green) > 5, f"the chest marker is hidden in some front views: its pixels per view {green}"


def test_front_is_the_pelvis_heading(toy):
    from reports.keyframes import body_track

    T = 4
    poses = np.zeros((T, 24, 3))
    poses[1, 0] = [0.0, np.pi / 2, 0.0]        # turned to face +X
    poses[2, 0] = [np.pi, 0.0, 0.0]            # upside down (half a somersault): still the same heading
    poses[3, 0] = [0.0, 0.0, np.pi / 2]        # on its side (a cartwheel): the pelvis' forward axis
    fit, _ = make_fit(toy, poses)
    front = body_track(fit, toy).front
    np.testing.assert_allclose(front, [[0, 0, 1], [1, 0, 0], [0, 0, 1], [0, 0, 1]], atol=1e-6)


# --- markers, units --------------------------------------------------------------------------------------------

def test_markers_outside_the_layout_are_not_drawn_missing(tmp_path, toy):
    from reports.trial_report import write_trial_report

    fit, trial = make_fit(toy, arm_wave(), drop=("M3",), extra=2)
    rep = write_trial_report(fit, trial, toy, tmp_path, n_frames=2, video_frames=0, size=(60, 80))
    html = rep.html.read_text()
    rows = re.findall(r"<tr><td>(M\d+)</td><td>[^<]*</td><td>([^<]*)</td>", html)
    assert [m for m, _ in rows] == [f"M{i}" for i in range(10) if i != 3]
    assert all(float(share) == 0.0 for _, share in rows), rows
    assert "not in this trial" in html and "M3" in html.split("not in this trial")[1].split("</p>")[0]
    assert "X0, X1" in html and "not in layout toy" in html
    note = [f for f in rep.verdict.findings if "M3" in f.what]
    assert note and note[0].level == "note" and rep.verdict.level == "OK"


_UNITLESS = {"frames", "fitted frames", "marker", "name", "version", "representation", "dim", "body model", "digest",
             "space", "eigenvalues", "sub-motion", "K general", "K own space for the same error",
             "K own space selected", "frames with a flagged marker", "frames flagged (swap / ghost / bad sample)"}


def _headers(html: str) -> list[str]:
    return re.findall(r"<th>([^<]*)</th>", html)


def _unlabelled(headers: list[str]) -> list[str]:
    unit = re.compile(r"\((mm|m|Hz|deg|unitless|components|frames)\b[^)]*\)|\(%[^)]*\)")
    return [h for h in headers if h not in _UNITLESS and not unit.search(h)]


def test_every_trial_table_column_has_its_unit(tmp_path, toy, fitted):
    from reports.trial_report import write_trial_report

    fit, trial = fitted
    rep = write_trial_report(fit, trial, toy, tmp_path, n_frames=2, video_frames=0, size=(60, 80))
    headers = _headers(rep.html.read_text())
    assert len(headers) > 10 and not _unlabelled(headers), _unlabelled(headers)


@pytest.fixture(scope="module")
def built_prior(toy):
    from priors.build import BuildConfig, build_prior
    from priors.space import EmbeddingSpace
    from priors.synthetic import make_synthetic_sequences
    from priors.taxonomy import load_taxonomy

    seqs = make_synthetic_sequences(n_athletes=3, trials_per_athlete=1, frames_per_segment=30, seed=1)
    art = build_prior(seqs, load_taxonomy("diving"), BuildConfig("diving", "1.0.0"), toy,
                      created_utc="2026-01-01T00:00:00Z").artifact
    return EmbeddingSpace(art)


def test_prior_report_renders_pcs_and_curves_with_units(tmp_path, toy, built_prior):
    from body.model import BodyModel
    from reports.prior_report import write_prior_report

    space = built_prior
    rep = write_prior_report(space, tmp_path, BodyModel(toy))
    links = _links_resolve(rep.html)
    for m in space.spaces:
        assert f"pcs_{m}.png" in links
    img = _png(tmp_path / "pcs_general.png")
    assert img.std() > 10
    assert (tmp_path / "explained_variance.png").is_file() and "heldout_error.png" in links
    html = rep.html.read_text()
    headers = _headers(html)
    assert not _unlabelled(headers), _unlabelled(headers)
    units = space.evaluation["units"]
    assert f"general error at its K ({units})" in headers  # the table under the mm plot says it is in degrees
    if units != "mm":
        assert "general error at its K (mm)" in headers


def test_prior_report_says_why_there_is_no_held_out_plot(tmp_path, toy):
    from body.model import BodyModel
    from priors.build import BuildConfig, build_prior
    from priors.space import EmbeddingSpace
    from priors.synthetic import make_synthetic_sequences
    from priors.taxonomy import load_taxonomy
    from reports.prior_report import write_prior_report

    seqs = make_synthetic_sequences(n_athletes=1, trials_per_athlete=1, frames_per_segment=30, seed=2)
    art = build_prior(seqs, load_taxonomy("diving"), BuildConfig("diving", "1.0.1"), toy,
                      created_utc="2026-01-01T00:00:00Z").artifact
    rep = write_prior_report(EmbeddingSpace(art), tmp_path, BodyModel(toy))
    html = rep.html.read_text()
    assert "heldout_error.png" not in html
    assert "No held-out plot: fewer than two athletes" in html


def test_prior_report_variance_line_is_the_builds_threshold(tmp_path, toy):
    # the dotted line is the share the prior was built for (BuildConfig.variance), not a restated 0.95
    from body.model import BodyModel
    from priors.build import BuildConfig, build_prior
    from priors.space import EmbeddingSpace
    from priors.synthetic import make_synthetic_sequences
    from priors.taxonomy import load_taxonomy
    from reports.prior_report import write_prior_report

    seqs = make_synthetic_sequences(n_athletes=2, trials_per_athlete=1, frames_per_segment=30, seed=3)
    for variance, n_components, caption in ((0.8, None, "dotted line: 80 % of the variance"), (None, 2, None)):
        art = build_prior(seqs, load_taxonomy("diving"), BuildConfig("diving", "1.0.2", variance=variance,
                                                                     n_components=n_components), toy,
                          created_utc="2026-01-01T00:00:00Z").artifact
        html = write_prior_report(EmbeddingSpace(art), tmp_path / str(n_components), BodyModel(toy)).html.read_text()
        assert "explained_variance.png" in html
        if caption:
            assert caption in html and "95 %" not in html
        else:
            assert "dotted line" not in html
