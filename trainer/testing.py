"""Small, deterministic priors for tests, benchmarks and demos (built from `priors.synthetic` fits).

`make_test_space()` runs the real prior builder on simulated sub-motion clusters (diving taxonomy:
take-off, somersault, twist, entry, plus the general space) and returns an `EmbeddingSpace` with a content
digest, in well under a second. Not a real sport prior.
"""
from __future__ import annotations

from dataclasses import replace

__all__ = ["make_test_space"]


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
