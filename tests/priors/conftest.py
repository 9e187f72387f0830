"""Fixtures of the priors tests: a toy body model and simulated fits with sub-motion clusters."""
from __future__ import annotations

import pytest

from body.testing import make_toy_smpl_arrays
from priors.synthetic import make_synthetic_sequences
from priors.taxonomy import load_taxonomy


@pytest.fixture(scope="session")
def toy_body():
    return make_toy_smpl_arrays()


@pytest.fixture(scope="session")
def diving():
    return load_taxonomy("diving")


@pytest.fixture(scope="session")
def sequences():
    """6 athletes x 3 trials x 4 sub-motions x 60 frames, each bin ~3-D plus noise."""
    return make_synthetic_sequences(n_athletes=6, trials_per_athlete=3, frames_per_segment=60, seed=0)


@pytest.fixture(scope="session")
def built(sequences, diving, toy_body):
    from priors.build import BuildConfig, build_prior

    return build_prior(sequences, diving, BuildConfig("diving", "1.0.0"), toy_body,
                       created_utc="2026-01-01T00:00:00Z")
