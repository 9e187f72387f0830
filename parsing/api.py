"""What the `sportscap parse` commands call: train a parser from data sets, run one on a motion file."""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from parsing.data import concat, read_data
from parsing.errors import UserInputError
from parsing.features import Motion, motion_features, read_motion
from parsing.training import (MODEL_FILE, Prediction, TrainConfig, TrainResult, check_prior, load_parser, parse,
                              save_parser, train_parser)

__all__ = ["train", "run", "RunResult", "default_model_dir"]


def _space(prior: str | None, registry: str | Path | None):
    if prior is None:
        return None
    import priors

    return priors.load(prior, registry=registry)


def train(data: Sequence[str | Path], out: str | Path, *, prior: str | None = None, registry: str | Path | None = None,
          streams: str = "J+B+P", head: str = "samb", epochs: int | None = None, seed: int | None = None,
          val_athletes: int = 0, force: bool = False, progress: Callable[[dict], None] | None = None) -> TrainResult:
    """Train on the union of the data sets; `val_athletes` (> 0) holds that many athletes out for the per-epoch
    history. Writes OUT/parser.pt and OUT/training.json; refuses an existing model unless `force`."""
    from parsing.model import ModelConfig

    if not data:
        raise UserInputError("no data sets given (--data)")
    out = Path(out)
    if (out / MODEL_FILE).exists() and not force:
        raise UserInputError("a parsing model exists here already", path=out, hint="pass --force to replace it")
    try:
        mcfg = ModelConfig(streams=streams, head=head)
    except ValueError as exc:
        raise UserInputError(str(exc)) from None
    if "P" in streams and prior is None:
        raise UserInputError("the P-stream reads the pose coefficients of a prior: pass --prior (e.g. diving@1.0.0 "
                             "or an SMES .json), or --streams J+B")
    ds = concat([read_data(p) for p in data])
    val = None
    if val_athletes:
        people = sorted(set(ds.athlete.tolist()))
        if val_athletes >= len(people):
            raise UserInputError(f"--val-athletes {val_athletes} leaves no athlete to train on ({len(people)} in the data)")
        held = set(people[-val_athletes:])
        mask = np.array([a in held for a in ds.athlete])
        ds, val = ds.subset(~mask), ds.subset(mask)
    space = _space(prior, registry)
    kw = {k: v for k, v in dict(epochs=epochs, seed=seed).items() if v is not None}
    res = train_parser(ds, space, mcfg, TrainConfig(**kw), val=val, prior_spec=str(prior or ""), progress=progress)
    save_parser(out, res, {"data": [str(p) for p in data], "samples": len(ds)})
    return res


@dataclass(frozen=True)
class RunResult:
    prediction: Prediction
    motion: Motion
    model: Path


def default_model_dir() -> Path | None:
    env = os.environ.get("SPORTSCAP_PARSER")
    return Path(env) if env else None


def run(path: str | Path, model: str | Path | None = None, *, prior: str | None = None,
        registry: str | Path | None = None) -> RunResult:
    """Parse one motion file (a fit .h5, a fit export or `sportscap infer` smpl.npz, a simulator truth .npz)."""
    model = Path(model) if model is not None else default_model_dir()
    if model is None:
        raise UserInputError("no parsing model: pass --model DIR (from 'sportscap parse train') or set SPORTSCAP_PARSER")
    bundle = load_parser(model)
    motion = read_motion(path)          # a bad input fails before the prior is loaded
    space = None
    if bundle.prior:
        spec = prior or bundle.prior.get("spec")
        if not spec:
            raise UserInputError(f"the model records no prior to load (trained with {bundle.prior['name']}@"
                                 f"{bundle.prior['version']}): pass it with --prior", path=model)
        space = _space(spec, registry)
        check_prior(bundle, space, model)
    return RunResult(parse(bundle, motion_features(motion), space), motion, model)
