"""Training drives the loss down, resumes to the same weights, refuses other priors; inference writes npz + video."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch

from trainer.checkpoint import load_checkpoint
from trainer.errors import CheckpointMismatchError
from trainer.inference import infer
from trainer.losses import LossWeights, total_loss
from trainer.prior import PriorTables
from trainer.training import TrainConfig, build_model, dataset_tensors, train


def _cfg(data, out, **kw):
    base = dict(prior="toy-diving@1.0.0", data=str(data), out=str(out), epochs=2, batch_size=12, width=8,
                hidden=32, progress=False, held_out=0.25, ckpt_every=2)
    base.update(kw)
    return TrainConfig(**base)


def test_tiny_overfit_drives_the_loss_down(space, body_model, tiny_data):
    torch.manual_seed(0)
    tables = PriorTables.from_space(space)
    cfg = _cfg("x", "x")
    model = build_model(tables, body_model, cfg)
    t = dataset_tensors(tiny_data, tables)
    from trainer.training import _batch

    b = _batch(t, torch.arange(8), "cpu")
    b["theta"], b["has_gt"] = b["poses"][:, 1:].flatten(1), torch.ones(8, dtype=torch.bool)
    w = torch.as_tensor(tables.weights)[b["submotion"]]
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(40):
        model.train()
        p = model(b["images"], b["submotion"])
        loss = total_loss(p, b, torch.zeros_like(p.alpha), w, LossWeights()).total
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.5 * losses[0], losses[::8]


def test_resume_after_a_kill_gives_the_same_weights(space, body_model, tiny_dataset, tmp_path):
    full = train(_cfg(tiny_dataset, tmp_path / "full"), space=space, body_model=body_model)
    assert full.finished and full.steps == 6
    part = train(_cfg(tiny_dataset, tmp_path / "cut", max_steps=4), space=space, body_model=body_model)
    assert not part.finished and part.steps == 4
    resumed = train(_cfg(tiny_dataset, tmp_path / "cut"), space=space, body_model=body_model)
    assert resumed.finished and resumed.steps == 6
    a = load_checkpoint(tmp_path / "full" / "checkpoints" / "last.pt")["model"]
    b = load_checkpoint(tmp_path / "cut" / "checkpoints" / "last.pt")["model"]
    for k in a:
        torch.testing.assert_close(a[k], b[k], atol=0, rtol=0, msg=k)
    m = full.metrics
    assert {"pck@0.3", "pck@0.5", "mpjpe_mm", "submotion_accuracy", "per_submotion"} <= set(m)
    assert (tmp_path / "full" / "metrics.json").exists() and (tmp_path / "full" / "run.json").exists()


@pytest.fixture(scope="module")
def trained_run(space, body_model, tiny_dataset, tmp_path_factory):
    run = tmp_path_factory.mktemp("run") / "r"
    train(_cfg(tiny_dataset, run, epochs=1), space=space, body_model=body_model)
    return run


def test_a_different_prior_is_refused(trained_run, other_space, body_model, tiny_dataset, space):
    with pytest.raises(CheckpointMismatchError, match="digest"):
        train(_cfg(tiny_dataset, trained_run, epochs=1), space=other_space, body_model=body_model)
    with pytest.raises(CheckpointMismatchError, match="mode"):
        train(_cfg(tiny_dataset, trained_run, epochs=1, space="general"), space=space, body_model=body_model)
    with pytest.raises(CheckpointMismatchError, match="lr"):
        train(_cfg(tiny_dataset, trained_run, epochs=1, lr=0.5), space=space, body_model=body_model)


def test_a_different_body_model_is_refused(trained_run, tmp_path):
    from body.model import BodyModel
    from body.testing import make_toy_smpl_arrays

    other = BodyModel(make_toy_smpl_arrays(num_betas=6))
    with pytest.raises(CheckpointMismatchError, match="body model"):
        infer(tmp_path, trained_run, tmp_path / "o", body_model=other)


def test_inference_writes_a_valid_npz_and_overlay(trained_run, body_model, tiny_data, tmp_path):
    import cv2

    from body.model import BodyModel

    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(4):
        cv2.imwrite(str(frames / f"{i:02d}.png"), cv2.resize(tiny_data.images[i], (48, 40))[..., ::-1])
    res = infer(frames, trained_run, tmp_path / "out", body_model=body_model, submotion="twist")
    z = np.load(res.npz)
    assert z["poses"].shape == (4, 156) and z["trans"].shape == (4, 3) and np.isfinite(z["poses"]).all()
    assert not z["poses"][:, 66:].any() and not z["trans"].any()
    assert z["betas"].ndim == 1 and float(z["mocap_framerate"]) == 30.0 and float(z["mocap_frame_rate"]) == 30.0
    assert str(z["gender"]) == "neutral" and str(z["up_axis"]) == "Z"
    np.testing.assert_array_equal(z["world_rotation"], [[1, 0, 0], [0, 0, -1], [0, 1, 0]])  # y up -> z up
    # the toy model is no SMPL file: its betas are said not to be SMPL's, and which model they belong to
    assert str(z["surface_model_type"]) == body_model.model_id and "not SMPL betas" in str(z["betas_note"])
    assert str(z["body_model_digest"]) == body_model.digest
    # the same meaning as `fit export`: a Z-up world; turned back, the body is the network's camera-frame one
    pose = np.concatenate([z["poses"][:, :66], z["smpl_hand_pose"]], 1).reshape(4, 24, 3)
    bm = BodyModel(body_model.arrays, dtype=torch.float64)
    with torch.no_grad():
        j = bm(torch.as_tensor(pose), torch.as_tensor(z["betas_per_frame"], dtype=torch.float64)).joints.numpy()
    j = (j - j[:, :1]) @ z["world_rotation"]          # Z-up -> camera frame (world_rotation is orthonormal)
    np.testing.assert_allclose(j, z["joints3d"], atol=1e-4)
    assert z["joints2d"].shape == (4, 25, 2) and z["alpha"].shape[0] == 4
    assert list(z["submotion_names"][z["submotion"]]) == ["twist"] * 4
    cap = cv2.VideoCapture(str(res.overlay))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 4


def test_cli_errors_are_one_line(tmp_path, smes_dir):
    res = subprocess.run([sys.executable, "-m", "cli", "train", "--prior", str(smes_dir / "diving_smpl_pose_pca.json"),
                          "--data", str(tmp_path / "none"), "--out", str(tmp_path / "run")],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode != 0 and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr
    res = subprocess.run([sys.executable, "-m", "cli", "infer", str(tmp_path), "--run", str(tmp_path / "nope"),
                          "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 1 and "not a training run" in res.stderr
