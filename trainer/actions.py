"""What `sportscap train` and `sportscap train-synth` call (parse there, work here, print there). `None`
options take the library's defaults (`TrainConfig`, `LossWeights`, `SynthConfig`)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from core.options import given

__all__ = ["SynthOutcome", "SynthPlan", "synthesize", "train", "train_json"]


def train(*, prior: str, data: str | Path, out: str | Path, epochs: int | None = None, batch_size: int | None = None,
          lr: float | None = None, backbone: str | None = None, width: int | None = None, device: str | None = None,
          seed: int | None = None, no_prior_loss: bool = False, space: str | None = None,
          prior_target: str | None = None, augment: bool = True, w_prior: float | None = None,
          w_data: float | None = None, w_smpl: float | None = None, w_cls: float | None = None,
          val_every: int | None = None, body_model: str = "default", registry: str | Path | None = None,
          progress: bool = True, class_weights: str | None = None):
    """Train (or resume) the run in `out` on the paired dataset `data` and the prior `prior`; a `TrainResult`."""
    import trainer
    from trainer import LossWeights, TrainConfig

    weights = LossWeights(**given(prior=w_prior, data=w_data, smpl=w_smpl, cls=w_cls))
    cfg = TrainConfig(prior=prior, data=str(data), out=str(out), no_prior_loss=no_prior_loss, augment=augment,
                      weights=weights, body_model=body_model, registry=None if registry is None else str(registry),
                      progress=progress,
                      **given(epochs=epochs, batch_size=batch_size, lr=lr, backbone=backbone, width=width,
                              device=device, seed=seed, space=space, prior_target=prior_target, val_every=val_every,
                              class_weights=class_weights))
    return trainer.train(cfg)


def train_json(res) -> dict[str, Any]:
    """What `train --json` prints: paths (run, checkpoints, metrics file) and the held-out figures of a run."""
    ck = res.run / "checkpoints"
    return {"run": str(res.run), "steps": res.steps, "epochs_done": res.epochs_done, "finished": res.finished,
            "seconds_per_step": round(res.seconds_per_step, 4),
            "checkpoints": {n: str(ck / f"{n}.pt") if (ck / f"{n}.pt").is_file() else None for n in ("best", "last")},
            "metrics_file": str(res.run / "metrics.json"), "metrics": res.metrics, "baseline": res.baseline}


@dataclass(frozen=True)
class SynthPlan:
    """What is about to be rendered (the library's n and size when not given)."""

    n: int
    size: int
    prior: str                  # name@version


@dataclass(frozen=True)
class SynthOutcome:
    path: Path                  # the pairs.h5 written
    pairs: int
    size: int
    held_out: int               # pairs marked held out
    prior: str                  # name@version
    submotions: dict[str, int]  # pairs per sub-motion, in the dataset's order

    def to_dict(self) -> dict[str, Any]:
        return {"path": str(self.path), "pairs": self.pairs, "size": self.size, "held_out": self.held_out,
                "prior": self.prior, "submotions": dict(self.submotions)}


def synthesize(prior: str, out: str | Path, *, n: int | None = None, size: int | None = None, seed: int | None = None,
               held_out: float | None = None, yaw: float | None = None, pitch: float | None = None,
               body_model: str = "default", registry: str | Path | None = None, overwrite: bool = False,
               start: Callable[[SynthPlan], None] | None = None,
               progress: Callable[[int, int], None] | None = None) -> SynthOutcome:
    """Render a synthetic paired dataset from `prior` into OUT/pairs.h5 (an existing one is refused before the
    rendering unless `overwrite`). start(plan) is called once before rendering, progress(done, total) during it."""
    import priors
    import trainer
    from body import load_body_model
    from pairs.format import refuse_existing_pairs, write_pairs
    from trainer import SynthConfig

    if not overwrite:  # before rendering: say it now, not after minutes of work
        refuse_existing_pairs(out)
    space = priors.load(prior, registry=registry)
    model = load_body_model(body_model)
    cfg = SynthConfig(**given(n=n, size=size, seed=seed, held_out=held_out, yaw_range=yaw, pitch_range=pitch))
    spec = f"{space.name}@{space.version}"
    if start is not None:
        start(SynthPlan(cfg.n, cfg.size, spec))
    data = trainer.make_synthetic(space, model, cfg, progress=progress)
    path = write_pairs(out, data, overwrite=overwrite)
    return SynthOutcome(Path(path), len(data), cfg.size, int((data.split == 1).sum()), spec,
                        {m: int((data.submotion == i).sum()) for i, m in enumerate(data.submotions)})
