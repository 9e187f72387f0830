"""The fitter reports progress a person can follow: stage 1 step by step, stage 2 within a chunk."""
from __future__ import annotations

import numpy as np
import pytest

from body.testing import make_toy_smpl_arrays
from body.markers import MarkerLayout
from fit import FitConfig
from fit.calibrate import CalibrationInput, calibrate_subject, calibration_steps
from fit.pipeline import fit_trial
from fit.prior import default_pose_prior
from body.kinematics import BodyShape
from simulate.synthetic_trial import make_synthetic_trial

FAST = FitConfig(calib_frames=12, calib_iters=4, anneal=(1.0, 0.25), chunk_frames=100)


@pytest.fixture(scope="module")
def calibrated():
    toy = make_toy_smpl_arrays(num_betas=4)
    st = make_synthetic_trial(toy, frames=250, noise_m=0.002, seed=8)
    shape = BodyShape.from_model(toy, FAST.num_betas)
    prior = default_pose_prior()
    M = len(st.vertex_ids)
    lay = MarkerLayout("toy", st.trial.labels, st.vertex_ids, np.full(M, 0.0095), ("",) * M, toy.model_id,
                       toy.digest)
    inp = [CalibrationInput(st.trial.markers, ~st.trial.missing, st.trial.times)]
    seen: list[tuple[int, int]] = []
    calib = calibrate_subject(shape, inp, lay.labels, lay.vertex_ids, lay.offsets_m, prior, FAST,
                              progress=lambda d, n: seen.append((d, n)))
    return shape, calib, st, lay, prior, seen


def test_calibration_reports_every_step(calibrated):
    *_, seen = calibrated
    total = calibration_steps(1, FAST)
    assert total == 1 + 2 * 4 + 1  # one quick track, 4 Gauss-Newton iterations per anneal step, one re-solve
    assert seen == [(d, total) for d in range(1, total + 1)]


def test_stage2_progress_moves_within_a_chunk(calibrated, tmp_path):
    shape, calib, st, lay, prior, _ = calibrated
    seen: list[int] = []
    fit_trial(shape, calib, st.trial, lay, prior, FAST, work_dir=tmp_path, progress=lambda d, t: seen.append(d))
    assert seen[0] == 0 and seen[-1] == 250 and seen == sorted(seen)
    first_chunk = [d for d in seen if 0 < d < 100]
    assert len(set(first_chunk)) >= 3, seen  # moves inside the first 100-frame chunk, not only at its end
    assert {100, 200, 250} <= set(seen)

    # resumed: the chunks on disk are not reported one by one (a rate from them would be made up); the
    # first report is where the computing starts
    (tmp_path / "chunk-00002.npz").unlink()
    again: list[int] = []
    fit_trial(shape, calib, st.trial, lay, prior, FAST, work_dir=tmp_path, progress=lambda d, t: again.append(d))
    assert again[0] == 200 and again[-1] == 250 and min(again) == 200


def test_fully_resumed_trial_reports_its_end(calibrated, tmp_path):
    shape, calib, st, lay, prior, _ = calibrated
    fit_trial(shape, calib, st.trial, lay, prior, FAST, work_dir=tmp_path)
    seen: list[tuple[int, int]] = []
    fit_trial(shape, calib, st.trial, lay, prior, FAST, work_dir=tmp_path, progress=lambda d, t: seen.append((d, t)))
    assert seen == [(250, 250)]
