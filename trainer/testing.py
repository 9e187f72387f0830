"""Small, deterministic priors for tests, benchmarks and demos (built from `priors.synthetic` fits).

`make_test_space()` runs the real prior builder on simulated sub-motion clusters (diving taxonomy:
take-off, somersault, twist, entry, plus the general space) and returns an `EmbeddingSpace` with a content
digest, in well under a second. Not a real sport prior. `make_smes_space()` derives one space per
coefficient-quartile bin of a released SMES space (real diving poses) for benchmarks: bins, not sub-motions.
"""
from __future__ import annotations

from dataclasses import replace

__all__ = ["make_smes_space", "make_test_space"]


def make_test_space(name: str = "toy-diving", version: str = "1.0.0", n_components: int = 4, seed: int = 0,
                    body_model_digest: str = ""):
    from priors import EmbeddingSpace, artifact_digest
    from priors.build import BuildConfig, build_prior
    from priors.synthetic import make_synthetic_sequences
    from priors.taxonomy import load_taxonomy

    seqs = make_synthetic_sequences(n_athletes=3, trials_per_athlete=1, frames_per_segment=40, seed=seed,
                                    body_model_digest=body_model_digest)
    art = build_prior(seqs, load_taxonomy("diving"), BuildConfig(name=name, version=version,
                                                                  n_components=n_components)).artifact
    return EmbeddingSpace(replace(art, content_digest=artifact_digest(art)))


def make_smes_space(smes_path, name: str = "smes-diving", version: str = "1.0.0", n_frames: float = 40000.0,
                    n_samples: int = 4000, n_components: int = 6, general_components: int = 12, seed: int = 0):
    """A prior of four coefficient-quartile bins derived from a released SMES v1.0 SMPL space (real sport poses).

    SMES stores unnormalized scatter eigenvalues; variances are taken as scatter / `n_frames` (an assumed
    frame count). Poses sampled from that ONE Gaussian are split into four bins "alpha0-q1".."alpha0-q4" by
    the quartiles of their first coefficient: they are not sub-motions (no phase of a move, no annotation;
    a classifier can only tell them apart by one pose direction). Each bin gets its own PCA
    (`n_components`), and all poses a general space (`general_components`). Real sub-motions from a
    lab-built prior: bench/prior_value.py.
    """
    import numpy as np

    from priors import EmbeddingSpace, PriorArtifact, Subspace, artifact_digest
    from priors.pca import StreamingPCA
    from priors.representations import REPRESENTATIONS
    from priors.smes import read_smes

    src = read_smes(smes_path).spaces["general"]
    rng = np.random.default_rng(seed)
    alpha = rng.standard_normal((n_samples, src.num_components)) * np.sqrt(src.eigenvalues / n_frames)
    poses = alpha @ src.components + src.mean
    edges = np.quantile(alpha[:, 0], [0.25, 0.5, 0.75])
    label = np.searchsorted(edges, alpha[:, 0])
    names = ("alpha0-q1", "alpha0-q2", "alpha0-q3", "alpha0-q4")

    def subspace(key, X, k):
        pca = StreamingPCA(n_components=k, variance=None).fit(X)
        return Subspace(name=key, mean=pca.mean_, components=pca.components_, eigenvalues=pca.explained_variance_,
                        weights=pca.weights_, n_frames=len(X))

    spaces = {nm: subspace(nm, poses[label == i], n_components) for i, nm in enumerate(names)}
    spaces["general"] = subspace("general", poses, general_components)
    rep = REPRESENTATIONS["smpl_body"]
    art = PriorArtifact(name=name, version=version, representation=rep.name, units=rep.units, spaces=spaces,
                        joint_names=rep.joint_names, origin="smes-derived", notes=make_smes_space.__doc__ or "")
    return EmbeddingSpace(replace(art, content_digest=artifact_digest(art)))
