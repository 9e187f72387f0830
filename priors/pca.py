"""Streaming PCA for embedding spaces (scikit-learn style: `__init__` stores, `fit` returns self, state ends in `_`).

Moments are accumulated chunk by chunk in float64 and merged with Chan et al.'s pairwise update
(count, mean, centred scatter), which gives the same covariance as sum/outer-product sums but without
their cancellation when the mean is large relative to the spread. Moments add, so per-athlete
accumulators combine into train/held-out/all sets without another pass over the frames.

Prior weights (Eq. 5 of SportsCap, L_prior = ||W (alpha_bar - alpha_hat)||): W_k = lambda_k^(-1/2), scaled so
that mean(W) = 1. lambda_k^(-1/2) makes ||W alpha||^2 the Mahalanobis distance of the coefficients (larger
eigenvalue -> smaller weight, as the paper asks); the scaling makes W independent of the overall scale of
the eigenvalues, so variances (scatter / (N - 1)) and unnormalized scatter give the same W.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.errors import UserInputError
from priors.errors import PriorError

# share of the total variance a space's K components must explain unless told otherwise (the paper's 95%)
DEFAULT_VARIANCE = 0.95

DEFAULT_CHUNK = 65536


@dataclass
class Moments:
    """n samples, their mean (D,) and centred scatter sum (D, D), float64."""

    n: int
    mean: np.ndarray
    scatter: np.ndarray

    @classmethod
    def zeros(cls, dim: int) -> "Moments":
        return cls(0, np.zeros(dim), np.zeros((dim, dim)))

    @classmethod
    def of(cls, X: np.ndarray, chunk_size: int = DEFAULT_CHUNK) -> "Moments":
        """Moments of the rows of X (N, D), computed chunk by chunk in float64."""
        m = cls.zeros(X.shape[1])
        for start in range(0, X.shape[0], chunk_size):
            m.add(X[start:start + chunk_size])
        return m

    def add(self, X: np.ndarray) -> "Moments":
        """Accumulate the rows of one chunk X (n, D) in place; returns self."""
        X = np.asarray(X, dtype=np.float64)
        if X.shape[0] == 0:
            return self
        mean_b = X.mean(axis=0)
        Xc = X - mean_b
        return self.merge(Moments(X.shape[0], mean_b, Xc.T @ Xc))

    def merge(self, other: "Moments") -> "Moments":
        """Fold `other` into self (in place); returns self."""
        if other.n == 0:
            return self
        if self.n == 0:
            self.n, self.mean, self.scatter = other.n, other.mean.copy(), other.scatter.copy()
            return self
        n = self.n + other.n
        delta = other.mean - self.mean
        self.scatter = self.scatter + other.scatter + np.outer(delta, delta) * (self.n * other.n / n)
        self.mean = self.mean + delta * (other.n / n)
        self.n = n
        return self

    def __add__(self, other: "Moments") -> "Moments":
        out = Moments(self.n, self.mean.copy(), self.scatter.copy())
        return out.merge(other)

    @property
    def covariance(self) -> np.ndarray:
        """(D, D) sample covariance, scatter / (n - 1)."""
        if self.n < 2:
            raise PriorError(f"a covariance needs at least 2 frames, got {self.n}")
        return self.scatter / (self.n - 1)


def prior_weights(eigenvalues: np.ndarray) -> np.ndarray:
    """(K,) eigenvalues (variances or scatter) -> (K,) L_prior weights W = lambda^-1/2 / mean(lambda^-1/2)."""
    lam = np.asarray(eigenvalues, dtype=np.float64)
    if lam.size == 0:
        return lam.copy()
    floor = max(float(lam.max()), 1e-300) * 1e-12  # a zero-variance direction must not give an infinite weight
    w = 1.0 / np.sqrt(np.maximum(lam, floor))
    return w / w.mean()


def choose_num_components(eigenvalues: np.ndarray, variance: float | None, n_components: int | None) -> int:
    """K: `n_components` if given, else the smallest K whose cumulative share of the total variance >= `variance`."""
    lam = np.asarray(eigenvalues, dtype=np.float64)
    D = lam.size
    if n_components is not None:
        if not 1 <= int(n_components) <= D:
            raise UserInputError(f"number of components must lie in [1, {D}], got {n_components}")
        return int(n_components)
    if variance is None or not 0.0 < variance <= 1.0:
        raise UserInputError(f"--variance must lie in (0, 1], got {variance}")
    total = lam.sum()
    if total <= 0:
        return 1
    ratio = np.cumsum(lam) / total
    return int(min(D, np.searchsorted(ratio, variance - 1e-12) + 1))


class StreamingPCA:
    """PCA from streamed chunks. Parameters (stored as given): n_components (int or None), variance (share of
    the total variance K must explain when n_components is None), chunk_size (rows per chunk in `fit`).

    After `fit`/`partial_fit` + `finalize` (or `fit_moments`):
      mean_ (D,), components_ (K, D) orthonormal rows, explained_variance_ (K,) eigenvalues of the covariance
      (divided by n - 1), all_variances_ (D,) every eigenvalue, total_variance_ (trace of the covariance),
      explained_variance_ratio_ (K,), cumulative_variance_ratio_ (D,), n_samples_seen_, n_components_, weights_ (K,).
    """

    def __init__(self, n_components: int | None = None, variance: float | None = DEFAULT_VARIANCE,
                 chunk_size: int = DEFAULT_CHUNK):
        self.n_components = n_components
        self.variance = variance
        self.chunk_size = chunk_size

    def partial_fit(self, X: np.ndarray) -> "StreamingPCA":
        """Accumulate the rows of X (n, D); call `finalize()` (or `fit`) to compute the components."""
        X = np.asarray(X)
        if not hasattr(self, "moments_"):
            self.moments_ = Moments.zeros(X.shape[1])
        for start in range(0, X.shape[0], self.chunk_size):
            self.moments_.add(X[start:start + self.chunk_size])
        return self

    def fit(self, X: np.ndarray) -> "StreamingPCA":
        """Fit on X (N, D) in chunks of `chunk_size` rows; X is not modified or copied whole."""
        from threadpoolctl import threadpool_limits

        if hasattr(self, "moments_"):
            del self.moments_
        with threadpool_limits(limits=1, user_api="blas"):  # chunk-sized products: threads cost more than they gain
            return self.partial_fit(X).finalize()

    def fit_moments(self, moments: Moments) -> "StreamingPCA":
        """Fit from accumulated moments (e.g. merged per-athlete accumulators)."""
        self.moments_ = moments
        return self.finalize()

    def finalize(self) -> "StreamingPCA":
        m = self.moments_
        cov = m.covariance
        vals, vecs = np.linalg.eigh(cov)
        order = np.argsort(vals)[::-1]
        vals = np.clip(vals[order], 0.0, None)  # tiny negative round-off of a PSD matrix
        vecs = vecs[:, order]
        # deterministic sign: the largest-magnitude entry of each component is positive
        signs = np.sign(vecs[np.argmax(np.abs(vecs), axis=0), np.arange(vecs.shape[1])])
        vecs = vecs * np.where(signs == 0, 1.0, signs)
        K = choose_num_components(vals, self.variance, self.n_components)
        total = float(np.trace(cov))
        self.mean_ = m.mean.copy()
        self.all_variances_ = vals
        self.total_variance_ = total
        self.cumulative_variance_ratio_ = np.cumsum(vals) / total if total > 0 else np.ones_like(vals)
        self.n_components_ = K
        self.components_ = np.ascontiguousarray(vecs[:, :K].T)
        self.explained_variance_ = vals[:K].copy()
        self.explained_variance_ratio_ = vals[:K] / total if total > 0 else np.zeros(K)
        self.n_samples_seen_ = int(m.n)
        self.weights_ = prior_weights(self.explained_variance_)
        return self

    def transform(self, X: np.ndarray) -> np.ndarray:
        """(N, D) -> (N, K) coefficients alpha = (X - mean) @ components^T."""
        return (np.asarray(X, dtype=np.float64) - self.mean_) @ self.components_.T

    def inverse_transform(self, alpha: np.ndarray) -> np.ndarray:
        """(N, k <= K) -> (N, D): alpha @ components[:k] + mean (Eq. 2)."""
        a = np.asarray(alpha, dtype=np.float64)
        return a @ self.components_[: a.shape[-1]] + self.mean_


__all__ = ["Moments", "StreamingPCA", "prior_weights", "choose_num_components", "DEFAULT_CHUNK"]
