"""The prior as the network uses it: every sub-motion's embedding space packed into padded tables.

`PriorTables.from_space(space, mode)` snapshots a `priors.EmbeddingSpace` (anything with its interface):
for sub-motion row m, theta = alpha[:K_m] @ components[m, :K_m] + mean[m] (Eq. 2 of SportsCap), where
rows beyond K_m are zero and masked out. The tables (a few KB) travel inside every checkpoint together
with the space's name, version and digest, so inference needs no registry and a checkpoint can refuse a
different prior. `decode` is a torch function (autograd, any device); it agrees with `space.decode`.

Representations: "smpl_body" (D = 69: joints 1..23 axis-angle, root excluded) or "smpl_full" (D = 72).
Modes: "per-submotion" (one space per sub-motion class, the paper's "Semantic" spaces) or "general" (the
space named "general" decodes every class, the paper's "General" ablation).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from trainer.errors import TrainerError, UserInputError

__all__ = ["GENERAL", "MODES", "PriorTables"]

GENERAL = "general"
MODES = ("per-submotion", "general")
_DIMS = {"smpl_body": 69, "smpl_full": 72}


@dataclass(frozen=True)
class PriorTables:
    """Padded per-class tables. M classes, K = max K_m, D pose dims.

    classes:    M sub-motion class names (the classifier's outputs, in order).
    means:      (M, D) float32, radians.  components: (M, K, D) float32, orthonormal rows.
    mask:       (M, K) bool, True for k < K_m.  weights: (M, K) float32 L_prior weights (0 where masked).
    """

    spec: str
    name: str
    version: str
    digest: str
    representation: str
    mode: str
    classes: tuple[str, ...]
    means: np.ndarray
    components: np.ndarray
    mask: np.ndarray
    weights: np.ndarray
    body_model_digest: str | None = None

    @property
    def dim(self) -> int:
        return int(self.means.shape[1])

    @property
    def max_components(self) -> int:
        return int(self.components.shape[1])

    @property
    def identity(self) -> dict:
        """What a checkpoint records and compares: name, version, digest, representation, mode, classes."""
        return {"name": self.name, "version": self.version, "digest": self.digest,
                "representation": self.representation, "mode": self.mode, "classes": list(self.classes)}

    @classmethod
    def from_space(cls, space, mode: str = "per-submotion", spec: str | None = None) -> "PriorTables":
        if mode not in MODES:
            raise UserInputError(f"--space must be one of {', '.join(MODES)}, got {mode!r}")
        rep = str(space.representation)
        if rep not in _DIMS:
            raise TrainerError(f"prior {space.name}@{space.version} has representation {rep!r}; the trainer "
                               f"needs SMPL pose parameters ({' or '.join(_DIMS)})")
        names = [str(s) for s in getattr(space, "spaces", space.submotions)]
        classes = [str(s) for s in space.submotions if s != GENERAL] or [GENERAL]
        if mode == "general":
            if GENERAL not in names:
                raise TrainerError(f"prior {space.name}@{space.version} has no '{GENERAL}' space",
                                   hint="use --space per-submotion, or rebuild the prior with a general space")
            sources = [GENERAL] * len(classes)
        else:
            sources = classes
        K = max(int(space.num_components(s)) for s in set(sources))
        D = _DIMS[rep]
        M = len(classes)
        means = np.zeros((M, D), np.float32)
        comps = np.zeros((M, K, D), np.float32)
        mask = np.zeros((M, K), bool)
        weights = np.zeros((M, K), np.float32)
        for i, s in enumerate(sources):
            k = int(space.num_components(s))
            means[i] = np.asarray(space.mean(s), np.float32).reshape(D)
            comps[i, :k] = np.asarray(space.components(s), np.float32).reshape(k, D)
            mask[i, :k] = True
            weights[i, :k] = np.asarray(space.prior_weights(s), np.float32).reshape(k)
        return cls(spec=spec or f"{space.name}@{space.version}", name=str(space.name), version=str(space.version),
                   digest=str(space.digest), representation=rep, mode=mode, classes=tuple(classes),
                   means=means, components=comps, mask=mask, weights=weights,
                   body_model_digest=getattr(space, "body_model_digest", None))

    def to_dict(self) -> dict:
        """Plain dict (numpy arrays as lists) for checkpoints."""
        d = dict(self.identity, spec=self.spec, body_model_digest=self.body_model_digest)
        d.update(means=self.means, components=self.components, mask=self.mask, weights=self.weights)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "PriorTables":
        return cls(spec=d["spec"], name=d["name"], version=d["version"], digest=d["digest"],
                   representation=d["representation"], mode=d["mode"], classes=tuple(d["classes"]),
                   means=np.asarray(d["means"], np.float32), components=np.asarray(d["components"], np.float32),
                   mask=np.asarray(d["mask"], bool), weights=np.asarray(d["weights"], np.float32),
                   body_model_digest=d.get("body_model_digest"))

    def class_index(self, name: str) -> int:
        if name not in self.classes:
            raise UserInputError(f"sub-motion {name!r} is not in prior {self.name}@{self.version} "
                                 f"(known: {', '.join(self.classes)})")
        return self.classes.index(name)

    def encode(self, theta: np.ndarray, m: np.ndarray) -> np.ndarray:
        """Project poses onto their class's space. theta: (N, D) radians; m: (N,) int -> alpha (N, K), 0 if masked."""
        theta = np.asarray(theta, np.float64)
        m = np.asarray(m, np.int64)
        alpha = np.einsum("nd,nkd->nk", theta - self.means[m], self.components[m])
        return (alpha * self.mask[m]).astype(np.float32)
