"""Sub-motion bins, PCA embedding spaces, versioned prior artifacts and the registry trainers pull from.

The trainer-facing API is `load(spec) -> EmbeddingSpace`; the rest builds, publishes and inspects priors.
Heavy dependencies (torch, scipy) are imported only where needed, so `priors.load` stays fast.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from priors.artifact import PriorArtifact, Subspace, artifact_digest, read_artifact, write_artifact
from priors.errors import (ArtifactFormatError, ArtifactIntegrityError, ArtifactVersionError,
                           IncompatibleBodyModelError, PriorError, PriorNotFoundError, PublishConflictError,
                           TaxonomyError)
from priors.registry import Registry
from priors.remote import open_registry
from priors.space import EmbeddingSpace
from priors.taxonomy import GENERAL


def load(spec: str | Path, registry: str | Path | None = None) -> EmbeddingSpace:
    """An EmbeddingSpace from 'name@1.0.0', 'name@latest' (registry folder, default
    `core.paths.default_registry_dir()`), a prior artifact `.h5` path or an SMES v1.0 `.json` path.

    Registry pulls are checked against the published sha256; every artifact's content digest is verified.
    """
    text = str(spec)
    path = Path(text)
    if path.suffix.lower() == ".json":
        from priors.smes import read_smes

        art = read_smes(path)
        return EmbeddingSpace(replace(art, content_digest=artifact_digest(art)), str(path))
    if "@" in text and not path.suffix.lower() in (".h5", ".hdf5"):
        path = open_registry(registry).path(text, check=True)
    return EmbeddingSpace(read_artifact(path, verify=True), str(path))


__all__ = [
    "GENERAL",
    "load",
    "EmbeddingSpace",
    "PriorArtifact",
    "Subspace",
    "Registry",
    "read_artifact",
    "write_artifact",
    "artifact_digest",
    "PriorError",
    "PriorNotFoundError",
    "PublishConflictError",
    "ArtifactFormatError",
    "ArtifactVersionError",
    "ArtifactIntegrityError",
    "IncompatibleBodyModelError",
    "TaxonomyError",
]
