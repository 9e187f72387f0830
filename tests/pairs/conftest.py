"""Fixtures of the pairs tests: a small, valid PairedData made of plain numpy arrays (no rendering)."""
from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture
def pairs_data():
    from pairs.format import PairedData

    rng = np.random.default_rng(0)
    n = 10
    return PairedData(images=rng.integers(0, 256, (n, 16, 16, 3), dtype=np.uint8),
                      joints2d=rng.uniform(0, 16, (n, 25, 2)).astype(np.float32),
                      visibility=rng.integers(0, 3, (n, 25)).astype(np.uint8),
                      bbox=np.tile(np.float32([10, 20, 64, 64]), (n, 1)),
                      submotion=rng.integers(-1, 2, n).astype(np.int16), submotions=("run", "jump"),
                      poses=rng.normal(0, 0.3, (n, 72)).astype(np.float32), betas=rng.normal(0, 1, (n, 4)).astype(np.float32),
                      joints3d=rng.normal(0, 0.5, (n, 24, 3)).astype(np.float32),
                      split=(np.arange(n) % 5 == 0).astype(np.uint8), source="test", meta={"k": 1})
