"""Reports render real images (right size, not blank, the body visible) and their HTML links resolve."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from body.testing import make_toy_smpl_arrays
from mocap_ingest.fit.result import Fit
from mocap_ingest.trial import Trial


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
    """A 12-frame 'fit' of the toy body waving an arm, with its trial (markers = model markers + noise)."""
    from mocap_ingest.fit.export import fitted_markers

    T, rng = 12, np.random.default_rng(0)
    poses = np.zeros((T, 24, 3))
    poses[:, 16, 2] = np.linspace(0.0, 1.2, T)  # raise the left arm
    trans = np.zeros((T, 3))
    trans[:, 1] = 1.0
    anchors = np.arange(0, toy.num_vertices, toy.num_vertices // 10)[:10]
    labels = tuple(f"M{i}" for i in range(len(anchors)))
    valid = np.ones(T, bool)
    valid[5] = False
    poses[5] = np.nan
    resid = np.abs(rng.normal(3.0, 1.0, (T, len(anchors))))
    resid[5] = np.nan
    resid[2:4, 3] = np.nan
    outlier = np.zeros((T, len(anchors)), bool)
    outlier[8, 1] = True
    fit = Fit(trial_id="s/t", subject="A01", rate_hz=60.0, betas=np.zeros(4), poses=poses, trans=trans,
              frame_valid=valid, marker_labels=labels, marker_residual_mm=resid, outlier=outlier,
              marker_anchors=anchors, marker_points=toy.v_template[anchors], marker_drift_mm=np.zeros(len(anchors)),
              layout_vertex_ids=anchors, layout_name="toy", body_model_id=toy.model_id,
              body_model_digest=toy.digest(), summary={"residual_median_mm": 3.0, "height_m": 1.77})
    markers = fitted_markers(fit, toy) + rng.normal(0, 0.003, (T, len(anchors), 3))
    missing = ~np.isfinite(markers).all(axis=2)
    trial = Trial(source="mem", subject="A01", rate_hz=60.0, first_frame=1, labels=labels, raw_labels=labels,
                  markers=markers, missing=missing, residuals=np.zeros((T, len(anchors))),
                  unlabeled=np.zeros((T, 0, 3)), unlabeled_labels=())
    return fit, trial


def test_trial_report_images_show_the_body(tmp_path, toy, fitted):
    from reports.trial_report import write_trial_report

    fit, trial = fitted
    rep = write_trial_report(fit, trial, toy, tmp_path, n_frames=3, video_frames=6, size=(120, 160))
    links = _links_resolve(rep.html)
    assert "fit_turntable.mp4" in links and rep.video.stat().st_size > 1000
    sheet = _png(tmp_path / "contact_sheet.png")
    assert sheet.std() > 10, "contact sheet is blank"
    skin = (np.abs(sheet.astype(int) - [217, 185, 155]).sum(axis=2) < 90)  # the mesh colour, shaded
    assert skin.mean() > 0.01, "no mesh pixels"
    heat = _png(tmp_path / "residuals.png")
    assert heat.shape[0] > 200 and heat.shape[1] > 600 and heat.std() > 10


def test_prior_report_renders_pcs_and_curves(tmp_path, toy):
    from body.model import BodyModel
    from priors.build import BuildConfig, build_prior
    from priors.space import EmbeddingSpace
    from priors.synthetic import make_synthetic_sequences
    from priors.taxonomy import load_taxonomy
    from reports.prior_report import write_prior_report

    seqs = make_synthetic_sequences(n_athletes=3, trials_per_athlete=1, frames_per_segment=30, seed=1)
    art = build_prior(seqs, load_taxonomy("diving"), BuildConfig("diving", "1.0.0"), toy,
                      created_utc="2026-01-01T00:00:00Z").artifact
    space = EmbeddingSpace(art)
    rep = write_prior_report(space, tmp_path, BodyModel(toy))
    links = _links_resolve(rep.html)
    for m in space.spaces:
        assert f"pcs_{m}.png" in links
    img = _png(tmp_path / "pcs_general.png")
    assert img.std() > 10
    assert (tmp_path / "explained_variance.png").is_file()
