"""Shared fixtures for the trainer tests: a toy body model, a small prior and a tiny rendered dataset."""
from __future__ import annotations

import pytest
import torch


@pytest.fixture(scope="session", autouse=True)
def _threads():
    torch.set_num_threads(1)


@pytest.fixture(scope="session")
def body_model():
    from body.model import BodyModel
    from body.testing import make_toy_smpl_arrays

    return BodyModel(make_toy_smpl_arrays())


@pytest.fixture(scope="session")
def space():
    from trainer.testing import make_test_space

    return make_test_space(seed=0)


@pytest.fixture(scope="session")
def other_space():
    from trainer.testing import make_test_space

    return make_test_space(seed=1)


@pytest.fixture(scope="session")
def tiny_data(space, body_model):
    from trainer.synthetic import SynthConfig, make_synthetic

    return make_synthetic(space, body_model, SynthConfig(n=48, size=32, seed=3, held_out=0.25))


@pytest.fixture(scope="session")
def tiny_dataset(tiny_data, tmp_path_factory):
    from pairs.format import write_pairs

    return write_pairs(tmp_path_factory.mktemp("pairs") / "ds", tiny_data).parent
