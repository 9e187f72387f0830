"""Fault models as pure functions: rates, shapes, no mutation, determinism; and the occlusion geometry."""
from __future__ import annotations

import numpy as np
import pytest

from core.errors import UserInputError
from simulate.faults import (FaultConfig, add_dropouts, add_noise, inject_swaps, make_ghosts,
                             neighbour_pairs)
from simulate.vicon import _rays_hit, seg_seg_distance


def _markers(T=400, K=20, seed=0):
    rng = np.random.default_rng(seed)
    base = rng.uniform(-0.3, 0.3, size=(K, 3)) + [0, 1, 0]
    return base[None] + 0.01 * np.sin(np.arange(T) / 20.0)[:, None, None]


def test_dropouts_reach_the_rate_as_contiguous_runs_and_keep_what_was_missing():
    rng = np.random.default_rng(0)
    start = np.zeros((500, 30), bool)
    start[100:120, 3] = True
    out = add_dropouts(start, 0.1, 12.0, rng)
    assert not start[~start].any() and start.sum() == 20                # input untouched
    assert out[100:120, 3].all()
    assert 0.1 <= out.mean() < 0.115
    runs = np.diff(np.concatenate([np.zeros((1, 30)), out, np.zeros((1, 30))]).astype(int), axis=0)
    lengths = np.nonzero(runs.T == -1)[1] - np.nonzero(runs.T == 1)[1]
    assert np.median(lengths) >= 5                                      # whole-marker dropouts, not speckle
    w = np.zeros((500, 30))
    w[:, :5] = 1.0
    biased = add_dropouts(np.zeros((500, 30), bool), 0.05, 12.0, np.random.default_rng(1), weights=w)
    assert biased[:, :5].sum() > 0.9 * biased.sum()                      # dropouts follow the weights


def test_swaps_exchange_neighbours_at_the_rate_without_overlap():
    m = _markers()
    labels = tuple(f"M{i}" for i in range(m.shape[1]))
    pairs = neighbour_pairs(m[0], 0.25)
    assert len(pairs) > 0
    missing = np.zeros(m.shape[:2], bool)
    out, miss, swaps = inject_swaps(m, missing, labels, pairs, 0.02, (2, 6), np.random.default_rng(0))
    assert sum(s.stop - s.start for s in swaps) >= 0.02 * 400 - 1
    busy = np.zeros(400, int)
    for s in swaps:
        a, b = labels.index(s.a), labels.index(s.b)
        np.testing.assert_array_equal(out[s.start:s.stop, a], m[s.start:s.stop, b])
        np.testing.assert_array_equal(out[s.start:s.stop, b], m[s.start:s.stop, a])
        busy[s.start:s.stop] += 1
        assert np.linalg.norm(m[0, a] - m[0, b]) < 0.25
    assert busy.max() == 1
    untouched = busy == 0
    np.testing.assert_array_equal(out[untouched], m[untouched])
    assert inject_swaps(m, missing, labels, pairs, 0.0, (2, 6), np.random.default_rng(0))[2] == ()


def test_ghosts_noise_and_config():
    m = _markers()
    g = make_ghosts(m, 0.5, (5, 60), np.random.default_rng(0))
    per_frame = np.isfinite(g).all(-1).sum(1)
    assert g.shape[0] == 400 and 0.2 < per_frame.mean() < 1.0
    assert make_ghosts(m, 0.0, (5, 60), np.random.default_rng(0)).shape == (400, 0, 3)
    n = add_noise(m, 0.0015, np.random.default_rng(0)) - m
    assert abs(n.std() - 0.0015) < 1e-4
    np.testing.assert_array_equal(add_noise(m, 0.0015, np.random.default_rng(4)),
                                  add_noise(m, 0.0015, np.random.default_rng(4)))
    assert not FaultConfig.clean().any
    with pytest.raises(UserInputError, match="gap_rate"):
        FaultConfig(gap_rate=1.5).validate()


def test_segment_distance_and_ray_test_against_a_naive_oracle():
    rng = np.random.default_rng(0)
    p1, q1, p2, q2 = (rng.normal(size=(200, 3)) for _ in range(4))
    s = np.linspace(0, 1, 201)
    naive = np.array([np.linalg.norm((a + s[:, None] * (b - a))[:, None] - (c + s[:, None] * (d - c))[None],
                                     axis=-1).min() for a, b, c, d in zip(p1, q1, p2, q2)])
    got = seg_seg_distance(p1, q1, p2, q2)
    assert np.all(got <= naive + 1e-9) and np.all(naive - got < 0.02)
    start = rng.normal(size=(2, 4, 3))
    cams = rng.normal(size=(3, 3)) * 4
    a, b = rng.normal(size=(2, 5, 3)), rng.normal(size=(2, 5, 3))
    r = rng.uniform(0.1, 0.6, 5)
    d = seg_seg_distance(start[:, :, None, None], cams[None, None, :, None], a[:, None, None], b[:, None, None])
    np.testing.assert_array_equal(_rays_hit(start, cams, a, b, r), (d < r).any(-1))
