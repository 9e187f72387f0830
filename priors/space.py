"""`EmbeddingSpace`: what a trainer holds. theta = alpha @ B^m + a^m (SportsCap Eq. 2), per sub-motion m.

Arrays in, arrays out: numpy stays numpy (float64), torch stays torch on the input's device and dtype
with autograd intact. Features are (..., D) vectors of the space's representation; rotation spaces also
accept (..., D/3, 3) and, for smpl_body, full (..., 24, 3) poses (joint 0 dropped).
"""
from __future__ import annotations

import logging
from typing import Any

import numpy as np

from priors.artifact import PriorArtifact, Subspace
from priors.errors import IncompatibleBodyModelError, PriorError
from priors.representations import REPRESENTATIONS
from priors.continuity import make_continuous, make_continuous_torch
from priors.taxonomy import GENERAL

log = logging.getLogger(__name__)


def _is_torch(x: Any) -> bool:
    return type(x).__module__.startswith("torch")


class EmbeddingSpace:
    """Per-sub-motion PCA spaces of one prior artifact. Build with `priors.load(...)`."""

    def __init__(self, artifact: PriorArtifact, path: str | None = None):
        self.artifact = artifact
        self.path = path
        self._torch_cache: dict = {}

    # ---------------------------------------------------------------- identity
    @property
    def name(self) -> str:
        return self.artifact.name

    @property
    def version(self) -> str:
        return self.artifact.version

    @property
    def digest(self) -> str:
        return self.artifact.content_digest

    @property
    def representation(self) -> str:
        return self.artifact.representation

    @property
    def units(self) -> str:
        return self.artifact.units

    @property
    def dim(self) -> int:
        return self.artifact.dim

    @property
    def submotions(self) -> tuple[str, ...]:
        """Sub-motion names, taxonomy order; the space over all bins is not one of them (see `spaces`)."""
        return tuple(k for k in self.artifact.spaces if k != GENERAL)

    @property
    def spaces(self) -> tuple[str, ...]:
        """Every space key: the sub-motions, then "general" when the artifact has it."""
        return tuple(self.artifact.spaces)

    @property
    def body_model_id(self) -> str:
        return self.artifact.body_model_id

    @property
    def body_model_digest(self) -> str:
        return self.artifact.body_model_digest

    @property
    def evaluation(self) -> dict:
        return self.artifact.evaluation

    def __repr__(self) -> str:
        return (f"EmbeddingSpace({self.name}@{self.version}, {self.representation}, D={self.dim}, "
                f"spaces={list(self.spaces)})")

    # ---------------------------------------------------------------- arrays
    def space(self, m: str = GENERAL) -> Subspace:
        try:
            return self.artifact.spaces[m]
        except KeyError:
            raise PriorError(f"prior {self.name}@{self.version} has no space '{m}' "
                             f"(has {', '.join(self.spaces)})") from None

    def num_components(self, m: str = GENERAL) -> int:
        return self.space(m).num_components

    def mean(self, m: str = GENERAL) -> np.ndarray:
        """(D,) a^m, in the representation's units."""
        return self.space(m).mean

    def components(self, m: str = GENERAL) -> np.ndarray:
        """(K, D) B^m, orthonormal rows."""
        return self.space(m).components

    def eigenvalues(self, m: str = GENERAL) -> np.ndarray:
        """(K,) eigenvalues as stored: variances, or unnormalized scatter when `eigenvalue_kind(m)` says so."""
        return self.space(m).eigenvalues

    def eigenvalue_kind(self, m: str = GENERAL) -> str:
        return self.space(m).eigenvalue_kind

    def prior_weights(self, m: str = GENERAL) -> np.ndarray:
        """(K,) W of L_prior = ||W (alpha_bar - alpha_hat)||; alpha_bar = 0 (coefficients are centred)."""
        return self.space(m).weights

    # ---------------------------------------------------------------- encode / decode
    def _flat(self, x, D: int):
        shape = tuple(x.shape)
        rep = REPRESENTATIONS.get(self.representation)
        if shape[-1] == D:
            return x, shape[:-1]
        if len(shape) >= 2 and shape[-1] == 3 and shape[-2] * 3 == D:
            return x.reshape(*shape[:-2], D), shape[:-2]
        if rep is not None and rep.name == "smpl_body" and len(shape) >= 2 and shape[-2:] == (24, 3):
            return x[..., 1:, :].reshape(*shape[:-2], D), shape[:-2]
        raise PriorError(f"{self.name}@{self.version}: input of shape {shape} does not hold {D}-D "
                         f"{self.representation} vectors")

    def _tensors(self, m: str, like):
        key = (m, like.device, like.dtype)
        if key not in self._torch_cache:
            import torch

            sp = self.space(m)
            ref = None if sp.reference is None else torch.as_tensor(sp.reference, dtype=like.dtype, device=like.device)
            self._torch_cache[key] = (torch.as_tensor(sp.mean, dtype=like.dtype, device=like.device),
                                      torch.as_tensor(sp.components, dtype=like.dtype, device=like.device), ref)
        return self._torch_cache[key]

    def encode(self, theta, m: str = GENERAL):
        """(..., D) features -> (..., K) coefficients alpha = (x - a^m) @ B^m^T.

        Rotation inputs are first moved to the representative of each joint rotation closest to the space's
        reference (the continuity fix the space was built with), so canonical and continuous rotvecs of the
        same pose encode alike.
        """
        sp = self.space(m)
        if _is_torch(theta):
            x, _ = self._flat(theta, sp.dim)
            mean, comp, ref = self._tensors(m, x)
            if ref is not None:
                x = make_continuous_torch(x.reshape(*x.shape[:-1], -1, 3), ref).reshape(x.shape)
            return (x - mean) @ comp.T
        x, _ = self._flat(np.asarray(theta, dtype=np.float64), sp.dim)
        if sp.reference is not None:
            x = make_continuous(x.reshape(*x.shape[:-1], -1, 3), sp.reference).reshape(x.shape)
        return (x - sp.mean) @ sp.components.T

    def decode(self, alpha, m: str = GENERAL):
        """(..., k) coefficients, k <= K (the first k components) -> (..., D) = alpha @ B^m[:k] + a^m."""
        sp = self.space(m)
        k = int(alpha.shape[-1])
        if k > sp.num_components:
            raise PriorError(f"{self.name}@{self.version} space '{m}' has {sp.num_components} components, "
                             f"got {k} coefficients")
        if _is_torch(alpha):
            mean, comp, _ = self._tensors(m, alpha)
            return alpha @ comp[:k] + mean
        return np.asarray(alpha, dtype=np.float64) @ sp.components[:k] + sp.mean

    def sample(self, m: str = GENERAL, n: int = 1, seed: int | None = None) -> np.ndarray:
        """(n, D) draws from the Gaussian N(a^m, B^T diag(variances) B) of space m (numpy, float64)."""
        sp = self.space(m)
        if sp.eigenvalue_kind != "variance":
            raise PriorError(f"{self.name}@{self.version} space '{m}' stores unnormalized scatter eigenvalues "
                             "(frame count unknown), so its variances are unknown and it cannot be sampled",
                             hint="rebuild the prior from fits, or sample alpha yourself with a chosen scale")
        rng = np.random.default_rng(seed)
        alpha = rng.standard_normal((int(n), sp.num_components)) * np.sqrt(sp.eigenvalues)
        return self.decode(alpha, m)

    # ---------------------------------------------------------------- compatibility
    def check_compatible(self, body_model: Any = None, representation: str | None = None) -> None:
        """Raise IncompatibleBodyModelError unless the prior fits `body_model` and `representation`.

        body_model: an SMPLArrays, BodyModel or JointModel (anything with a `.digest` string), or a digest string.
        A prior without a recorded digest (an SMES import) is accepted with a logged warning.
        """
        if representation is not None and representation != self.representation:
            raise IncompatibleBodyModelError(
                f"prior {self.name}@{self.version} is a {self.representation} space, not {representation}",
                hint="load a prior built for that representation")
        if body_model is None:
            return
        digest = _digest_of(body_model)
        if not self.body_model_digest:
            log.warning("prior %s@%s records no body model digest (origin: %s); cannot check it",
                        self.name, self.version, self.artifact.origin)
            return
        if digest != self.body_model_digest:
            raise IncompatibleBodyModelError(
                f"prior {self.name}@{self.version} was built for body model {self.body_model_id or '?'} "
                f"(digest {self.body_model_digest[:12]}), not this one (digest {str(digest)[:12]})",
                hint="use the body model the prior was built with, or rebuild the prior for this model")


def _digest_of(body_model: Any) -> str:
    """A digest string, or the `.digest` property of SMPLArrays, BodyModel, JointModel."""
    d = body_model if isinstance(body_model, str) else getattr(body_model, "digest", None)
    if isinstance(d, str):
        return d
    raise PriorError(f"cannot tell the digest of body model {type(body_model).__name__}")


__all__ = ["EmbeddingSpace"]
