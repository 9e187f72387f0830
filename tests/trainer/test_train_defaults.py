"""`sportscap train` / `train-synth` restate no default: TrainConfig, LossWeights and SynthConfig decide them."""
from __future__ import annotations

import dataclasses
import inspect

import pytest

import cli


class Stop(Exception):
    pass


def test_train_without_options_gives_the_library_config(monkeypatch, tmp_path):
    import trainer
    from trainer import LossWeights, TrainConfig

    seen = []

    def fake(cfg):
        seen.append(cfg)
        raise Stop

    monkeypatch.setattr(trainer, "train", fake)
    base = ["train", "--prior", "p@1.0.0", "--data", str(tmp_path), "--out", str(tmp_path / "run")]
    with pytest.raises(Stop):
        cli.main(base)
    assert seen[-1] == TrainConfig(prior="p@1.0.0", data=str(tmp_path), out=str(tmp_path / "run"))
    with pytest.raises(Stop):
        cli.main(base + ["--epochs", "3", "--w-data", "0", "--lr", "0.01"])
    assert seen[-1].epochs == 3 and seen[-1].lr == 0.01 and seen[-1].weights == dataclasses.replace(LossWeights(), data=0.0)


def test_train_help_states_the_library_defaults():
    import commands.train as cmd
    from trainer import LossWeights, SynthConfig, TrainConfig

    src = inspect.getsource(cmd.train)
    t, w = TrainConfig("p", "d", "o"), LossWeights()
    for v in (t.epochs, t.batch_size, t.lr, t.backbone, t.width, t.device, t.seed, t.space, t.prior_target,
              t.val_every, w.prior, w.data, w.smpl, w.cls):
        assert f"the library's {v})" in src, v
    src = inspect.getsource(cmd.synth)
    s = SynthConfig()
    for v in (s.n, s.size, s.seed, s.held_out, s.yaw_range, s.pitch_range):
        assert f"the library's {v})" in src, v


def test_train_synth_without_options_gives_the_library_config(monkeypatch, tmp_path):
    import priors
    import trainer
    from trainer import SynthConfig

    seen = []

    def fake(space, model, cfg, progress=None):
        seen.append(cfg)
        raise Stop

    monkeypatch.setattr(priors, "load", lambda *a, **k: type("S", (), {"name": "p", "version": "1.0.0"})())
    monkeypatch.setattr("body.load_body_model", lambda *a, **k: None)
    monkeypatch.setattr(trainer, "make_synthetic", fake)
    with pytest.raises(Stop):
        cli.main(["train-synth", "--prior", "p@1.0.0", "--out", str(tmp_path / "d")])
    assert seen[-1] == SynthConfig()


def test_infer_passes_only_what_was_given(monkeypatch, tmp_path):
    import commands.infer as cmd
    import trainer
    from trainer.inference import infer as real

    seen = []

    def fake(source, run, out, **kw):
        seen.append(kw)
        raise Stop

    monkeypatch.setattr(trainer, "infer", fake)
    base = ["infer", str(tmp_path), "--run", str(tmp_path), "--out", str(tmp_path / "o")]
    with pytest.raises(Stop):
        cli.main(base)
    assert seen[-1] == {"prior": None, "registry": None, "overlay": True}
    with pytest.raises(Stop):
        cli.main(base + ["--device", "cuda", "--checkpoint", "last"])
    assert seen[-1]["device"] == "cuda" and seen[-1]["checkpoint"] == "last" and "submotion" not in seen[-1]
    src, params = inspect.getsource(cmd.infer), inspect.signature(real).parameters
    for name in ("submotion", "checkpoint", "device"):
        assert f"the library's {params[name].default})" in src, name
