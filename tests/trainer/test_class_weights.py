"""The class-balanced sub-motion cross-entropy: weights from label counts, and a rare class it recovers."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from trainer.losses import class_balanced_weights, classification_loss


def test_weights_equalize_the_classes_total_weight_and_ignore_unlabelled_frames():
    labels = np.array([0] * 60 + [1] * 30 + [2] * 10 + [-1] * 7)
    w = class_balanced_weights(labels, 4)
    n = np.array([60, 30, 10, 0])
    np.testing.assert_allclose(w[:3] * n[:3], [100 / 3] * 3, rtol=1e-6)   # every present class weighs N / M'
    assert w[3] == 0.0                                                    # never seen: nothing to learn
    np.testing.assert_allclose(class_balanced_weights(np.repeat([0, 1, 2], 5), 3), 1.0)   # balanced set: plain CE


def _imbalanced(n_common, n_rare, seed):
    """Three overlapping 2D Gaussians; class 2 lies between the other two and is rare."""
    rng = np.random.default_rng(seed)
    means = np.array([[-1.5, 0.0], [1.5, 0.0], [0.0, 1.2]])
    counts = [n_common, n_common, n_rare]
    x = np.concatenate([rng.normal(means[c], 0.8, (k, 2)) for c, k in enumerate(counts)])
    y = np.repeat([0, 1, 2], counts)
    return torch.as_tensor(x, dtype=torch.float32), torch.as_tensor(y)


def _recall(weights):
    x, y = _imbalanced(400, 20, seed=0)
    torch.manual_seed(0)
    lin = torch.nn.Linear(2, 3)
    opt = torch.optim.Adam(lin.parameters(), lr=0.05)
    w = None if weights is None else torch.as_tensor(class_balanced_weights(y.numpy(), 3))
    for _ in range(300):
        opt.zero_grad()
        classification_loss(lin(x), y, w).backward()
        opt.step()
    xt, yt = _imbalanced(300, 300, seed=1)   # a balanced test set
    pred = lin(xt).argmax(-1)
    return [float((pred[yt == c] == c).float().mean()) for c in range(3)]


def test_the_balanced_loss_recovers_the_rare_class_that_plain_cross_entropy_drops():
    plain, balanced = _recall(None), _recall("balanced")
    assert plain[2] < 0.35            # plain CE: the rare class is rarely predicted (0.22 here)
    assert balanced[2] > 0.6          # balanced: most of its test frames are found (0.79 here)
    assert min(balanced[:2]) > 0.6    # at a bearable cost to the common ones


def test_an_unknown_weighting_is_refused():
    from trainer.errors import UserInputError
    from trainer.training import TrainConfig

    with pytest.raises(UserInputError, match="--class-weights"):
        TrainConfig(prior="p@1", data="d", out="o", class_weights="inverse").check()


def _cfg(data, out, **kw):
    from trainer.training import TrainConfig

    base = dict(prior="toy-diving@1.0.0", data=str(data), out=str(out), epochs=2, batch_size=12, width=8,
                hidden=32, progress=False, held_out=0.25, ckpt_every=2)
    base.update(kw)
    return TrainConfig(**base)


def test_training_uses_the_weights_and_a_resume_must_keep_them(space, body_model, tiny_dataset, tmp_path):
    from trainer.checkpoint import load_checkpoint, save_checkpoint
    from trainer.errors import CheckpointMismatchError
    from trainer.training import train

    plain = train(_cfg(tiny_dataset, tmp_path / "plain", max_steps=2), space=space, body_model=body_model)
    bal = train(_cfg(tiny_dataset, tmp_path / "bal", max_steps=2, class_weights="balanced"), space=space,
                body_model=body_model)
    assert plain.steps == bal.steps == 2
    a = load_checkpoint(tmp_path / "plain" / "checkpoints" / "last.pt")["model"]
    b = load_checkpoint(tmp_path / "bal" / "checkpoints" / "last.pt")["model"]
    assert any(not torch.equal(a[k], b[k]) for k in a)   # same seed, same data: only the weights differ
    with pytest.raises(CheckpointMismatchError, match="class_weights"):
        train(_cfg(tiny_dataset, tmp_path / "bal", class_weights="none"), space=space, body_model=body_model)
    # a checkpoint written before the option existed resumes as the default ("none")
    last = tmp_path / "plain" / "checkpoints" / "last.pt"
    ck = load_checkpoint(last)
    del ck["config"]["class_weights"]
    save_checkpoint(last, ck)
    assert train(_cfg(tiny_dataset, tmp_path / "plain"), space=space, body_model=body_model).finished


def test_reopening_a_finished_run_keeps_its_recorded_time_per_step(space, body_model, tiny_dataset, tmp_path):
    import json

    from trainer.training import train

    first = train(_cfg(tiny_dataset, tmp_path / "r", epochs=1), space=space, body_model=body_model)
    again = train(_cfg(tiny_dataset, tmp_path / "r", epochs=1), space=space, body_model=body_model)
    assert first.seconds_per_step > 0 and again.steps == first.steps
    assert again.seconds_per_step == first.seconds_per_step
    assert json.loads((tmp_path / "r" / "metrics.json").read_text())["seconds_per_step"] == first.seconds_per_step
