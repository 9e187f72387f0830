"""Streaming PCA against a numpy SVD oracle; streaming == batch; moments merge; K choice; prior weights."""
from __future__ import annotations

import numpy as np
import pytest

from core.errors import UserInputError
from priors.pca import Moments, StreamingPCA, choose_num_components, prior_weights


def data(n=3000, d=12, seed=0):
    rng = np.random.default_rng(seed)
    scales = np.geomspace(3.0, 0.01, d)
    return rng.normal(size=(n, d)) * scales @ np.linalg.qr(rng.normal(size=(d, d)))[0] + 5.0


def test_matches_numpy_svd_oracle():
    X = data()
    pca = StreamingPCA(n_components=5, chunk_size=257).fit(X)
    Xc = X - X.mean(0)
    _, s, vt = np.linalg.svd(Xc, full_matrices=False)
    var = s ** 2 / (len(X) - 1)
    np.testing.assert_allclose(pca.explained_variance_, var[:5], rtol=1e-10)
    np.testing.assert_allclose(pca.total_variance_, var.sum(), rtol=1e-10)
    np.testing.assert_allclose(np.abs(np.sum(pca.components_ * vt[:5], axis=1)), 1.0, atol=1e-8)
    np.testing.assert_allclose(pca.components_ @ pca.components_.T, np.eye(5), atol=1e-12)
    np.testing.assert_allclose(pca.mean_, X.mean(0), atol=1e-12)
    assert pca.n_samples_seen_ == len(X) and pca.n_components_ == 5


def test_streaming_equals_batch_and_moments_merge():
    X = data(n=2001)
    batch = StreamingPCA(n_components=4, chunk_size=10**6).fit(X)
    stream = StreamingPCA(n_components=4, chunk_size=64)
    for part in np.array_split(X, 7):
        stream.partial_fit(part)
    stream.finalize()
    np.testing.assert_allclose(stream.explained_variance_, batch.explained_variance_, rtol=1e-10)
    np.testing.assert_allclose(stream.components_, batch.components_, atol=1e-9)  # deterministic signs
    merged = Moments.of(X[:500]) + Moments.of(X[500:])
    np.testing.assert_allclose(merged.covariance, np.cov(X.T), rtol=1e-10, atol=1e-14)
    assert X.flags.writeable and X[0, 0] == data(n=2001)[0, 0]  # input untouched


def test_variance_threshold_and_errors():
    lam = np.array([5.0, 3.0, 1.0, 0.5, 0.5])
    assert choose_num_components(lam, 0.5, None) == 1
    assert choose_num_components(lam, 0.8, None) == 2
    assert choose_num_components(lam, 1.0, None) == 5
    with pytest.raises(UserInputError, match=r"\(0, 1\]"):
        choose_num_components(lam, 1.5, None)
    with pytest.raises(UserInputError, match=r"\[1, 5\]"):
        choose_num_components(lam, None, 9)
    pca = StreamingPCA(variance=0.95).fit(data())
    assert pca.cumulative_variance_ratio_[pca.n_components_ - 1] >= 0.95
    assert pca.cumulative_variance_ratio_[pca.n_components_ - 2] < 0.95


def test_prior_weights_decrease_with_eigenvalue_and_ignore_scale():
    lam = np.array([4.0, 1.0, 0.25])
    w = prior_weights(lam)
    assert np.all(np.diff(w) > 0) and np.isclose(w.mean(), 1.0)
    np.testing.assert_allclose(w, prior_weights(lam * 1234.5))  # scatter vs variance: same W
    np.testing.assert_allclose(w[0] / w[1], 0.5)
    assert np.all(np.isfinite(prior_weights(np.array([1.0, 0.0]))))
