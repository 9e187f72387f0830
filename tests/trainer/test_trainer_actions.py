"""`trainer.actions` from Python: `synthesize` and `train` return frozen dataclasses; `train_json` is what
`train --json` prints."""
from __future__ import annotations

import dataclasses

import pytest


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, space):
    from body.testing import make_toy_smpl_arrays, write_smplx_npz
    from priors.artifact import write_artifact

    tmp = tmp_path_factory.mktemp("actions")
    prior = tmp / "toy-prior.h5"
    write_artifact(space.artifact, prior)
    return tmp, str(prior), str(write_smplx_npz(make_toy_smpl_arrays(), tmp / "toy.npz"))


def test_synthesize_then_train(inputs, space):
    from trainer.actions import SynthOutcome, SynthPlan, synthesize, train, train_json
    from trainer.training import TrainResult

    tmp, prior, model = inputs
    plans, steps = [], []
    res = synthesize(prior, tmp / "pairs", n=12, size=16, held_out=0.25, body_model=model, start=plans.append,
                     progress=lambda d, t: steps.append((d, t)))
    spec = f"{space.name}@{space.version}"
    assert plans == [SynthPlan(12, 16, spec)] and steps[-1] == (12, 12)
    assert isinstance(res, SynthOutcome) and res.path == tmp / "pairs" / "pairs.h5" and res.path.is_file()
    assert res.pairs == 12 and res.size == 16 and res.prior == spec and sum(res.submotions.values()) == 12
    assert res.to_dict()["path"] == str(res.path) and list(res.to_dict()) == ["path", "pairs", "size", "held_out",
                                                                           "prior", "submotions"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.pairs = 0

    run = train(prior=prior, data=tmp / "pairs", out=tmp / "run", epochs=1, batch_size=6, width=8, body_model=model,
                progress=False)
    assert isinstance(run, TrainResult) and run.run == tmp / "run" and run.finished and run.epochs_done == 1
    doc = train_json(run)
    assert doc["run"] == str(tmp / "run") and doc["checkpoints"]["last"] == str(tmp / "run" / "checkpoints" / "last.pt")
