"""The reports open in a real browser (headless Chromium): every image loads and every video plays.

Browsers refuse the mp4v MP4s OpenCV writes by default (MEDIA_ERR_SRC_NOT_SUPPORTED); the control test
shows the check sees that, so a pass means the report's video really decodes. Chromium is Debian's
`chromium` (installed by .ci/run); without it these tests skip, or fail when CI=true.
"""
from __future__ import annotations


import numpy as np
import pytest
from chromium_page import find_chromium, page_media
from synthetic_fits import arm_wave, make_fit

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def chromium() -> str:
    return find_chromium()


def _assert_all_loaded(media: dict, videos: int) -> None:
    assert not media["timed_out"], media
    assert media["images"] or videos, media
    for img in media["images"]:
        assert img["complete"] and img["width"] > 0, f"image did not load: {img}"
    assert len(media["videos"]) == videos, media
    for v in media["videos"]:
        assert v["error"] is None and v["readyState"] >= 2 and v["width"] > 0, f"video does not play: {v}"


def test_trial_report_plays_in_chromium(tmp_path, chromium):
    from body.testing import make_toy_smpl_arrays
    from reports.trial_report import write_trial_report

    toy = make_toy_smpl_arrays()
    fit, trial = make_fit(toy, arm_wave(20))
    rep = write_trial_report(fit, trial, toy, tmp_path, n_frames=3, video_frames=10, size=(90, 120),
                             video_size=(120, 160))
    _assert_all_loaded(page_media(rep.html), videos=1)


def test_prior_report_loads_in_chromium(tmp_path, chromium):
    from body.model import BodyModel
    from body.testing import make_toy_smpl_arrays
    from priors.build import BuildConfig, build_prior
    from priors.space import EmbeddingSpace
    from priors.synthetic import make_synthetic_sequences
    from priors.taxonomy import load_taxonomy
    from reports.prior_report import write_prior_report

    toy = make_toy_smpl_arrays()
    seqs = make_synthetic_sequences(n_athletes=3, trials_per_athlete=1, frames_per_segment=30, seed=1)
    art = build_prior(seqs, load_taxonomy("diving"), BuildConfig("diving", "1.0.0"), toy,
                      created_utc="2026-01-01T00:00:00Z").artifact
    rep = write_prior_report(EmbeddingSpace(art), tmp_path, BodyModel(toy))
    media = page_media(rep.html)
    _assert_all_loaded(media, videos=0)
    assert len(media["images"]) >= 7


def test_infer_overlay_plays_in_chromium(tmp_path, chromium):
    from trainer.inference import _write_overlay

    frames = [np.full((96, 128, 3), 30 * i, np.uint8) for i in range(8)]
    joints = np.tile(np.linspace([20, 20], [100, 80], 25)[None], (8, 1, 1))
    video = _write_overlay(tmp_path / "overlay.webm", frames, joints, 25.0)
    page = tmp_path / "index.html"
    page.write_text(f"<!doctype html><video src='{video.name}'></video>")
    _assert_all_loaded(page_media(page), videos=1)


def test_the_check_sees_a_video_the_browser_refuses(tmp_path, chromium):
    """Control: the mp4v MP4 the reports used to write fails this check (error 4 = MEDIA_ERR_SRC_NOT_SUPPORTED)."""
    import cv2

    w = cv2.VideoWriter(str(tmp_path / "old.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (64, 48))
    for i in range(5):
        w.write(np.full((48, 64, 3), 40 * i, np.uint8))
    w.release()
    (tmp_path / "missing.png").unlink(missing_ok=True)
    page = tmp_path / "index.html"
    page.write_text("<!doctype html><video src='old.mp4'></video><img src='missing.png'>")
    media = page_media(page)
    assert media["videos"][0]["error"] == 4 and media["videos"][0]["readyState"] < 2, media
    assert media["images"][0]["width"] == 0, media
    with pytest.raises(AssertionError):
        _assert_all_loaded(media, videos=1)
