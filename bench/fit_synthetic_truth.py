"""The figures tests/fit/test_fit.py asserts on (toy model, FAST settings), with the ground truth from body.lbs.

Prints, per test case: mean joint error (mm, joints of fit and truth both posed by body.lbs), height error (mm)
and the fit's median marker residual (mm). Usage: python bench/fit_synthetic_truth.py
"""
from __future__ import annotations

import dataclasses

import numpy as np
import torch

from body.kinematics import BodyShape
from body.model import BodyModel
from body.testing import make_toy_smpl_arrays
from fit import FitConfig, LayoutSpec, fit_trials
from simulate.synthetic_trial import make_synthetic_trial

FAST = FitConfig(calib_frames=12, calib_iters=4, anneal=(1.0, 0.25), chunk_frames=100)


def lbs_joints(model, poses, betas, trans):
    with torch.no_grad():
        out = BodyModel(model, dtype=torch.float64)(torch.tensor(poses), torch.tensor(np.tile(betas, (len(poses), 1))),
                                                    torch.tensor(trans))
    return out.joints.numpy()[:, :len(model.parents)]


def figures(model, st, trial=None):
    trial = st.trial if trial is None else trial
    lay = LayoutSpec("toy", trial.labels, st.vertex_ids, np.full(len(st.vertex_ids), 0.0095))
    (fit,) = fit_trials(model, [trial], lay, FAST)
    v = fit.frame_valid
    err = np.linalg.norm(lbs_joints(model, fit.poses[v], fit.betas, fit.trans[v])
                         - lbs_joints(model, st.poses[v], st.betas, st.trans[v]), axis=-1).mean() * 1000
    shape = BodyShape.from_model(model)
    return err, abs(shape.height(fit.betas) - shape.height(st.betas)) * 1000, fit.summary["residual_median_mm"]


def main():
    torch.set_num_threads(1)
    toy = make_toy_smpl_arrays(num_betas=4)
    cases = {"recovers (seed 4, noise 2 mm, 10% gaps)":
             (make_synthetic_trial(toy, frames=240, noise_m=0.002, gap_fraction=0.1, seed=4), None)}
    st = make_synthetic_trial(toy, frames=120, noise_m=0.001, seed=5)
    mk, ms = st.trial.markers.copy(), st.trial.missing.copy()
    mk[:, 3], ms[:, 3] = np.nan, True
    cases["marker 3 never seen (seed 5)"] = (st, dataclasses.replace(st.trial, markers=mk, missing=ms))
    st = make_synthetic_trial(toy, frames=160, noise_m=0.001, seed=7)
    mk = st.trial.markers.copy()
    b = int(np.argmax(np.linalg.norm(st.points - st.points[0], axis=1)))
    mk[60:80, [0, b]] = mk[60:80, [b, 0]]
    cases["label swap (seed 7)"] = (st, dataclasses.replace(st.trial, markers=mk))
    print(f"{'case':42s} {'joint mm':>9s} {'height mm':>10s} {'resid med mm':>13s}")
    for name, (st, trial) in cases.items():
        e, h, r = figures(toy, st, trial)
        print(f"{name:42s} {e:9.3f} {h:10.3f} {r:13.3f}")


if __name__ == "__main__":
    main()
