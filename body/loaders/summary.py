"""A short description of a body model, as `sportscap body info` prints it."""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

__all__ = ["BodyModelSummary", "summarize_body_model"]


@dataclass(frozen=True)
class BodyModelSummary:
    """What a body model is. height_m: standing height at zero pose and zero betas, metres."""

    model_id: str
    source: str
    layout: str
    vertices: int
    joints: int
    betas: int
    faces: int
    height_m: float
    pose_blend_shapes: bool
    licence: str
    digest: str
    dropped: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["dropped"] = list(self.dropped)
        return d


def summarize_body_model(spec: str | Path = "default") -> BodyModelSummary:
    """Load `spec` ("default" or a path) and describe it."""
    import torch

    from body.loaders import load_body_arrays
    from body.model import BodyModel

    arrays = load_body_arrays(spec)
    model = BodyModel(arrays, dtype=torch.float64)
    licence = arrays.meta.get("licence") or arrays.meta.get("license") or "unknown"
    return BodyModelSummary(
        model_id=arrays.model_id, source=str(arrays.meta.get("source", spec)),
        layout=str(arrays.meta.get("layout", "smpl")), vertices=arrays.num_vertices, joints=arrays.num_joints,
        betas=arrays.num_betas, faces=int(arrays.faces.shape[0]), height_m=float(model.height()),
        pose_blend_shapes=arrays.posedirs is not None,
        licence=licence if isinstance(licence, str) else str(licence), digest=model.digest,
        dropped=tuple(str(d) for d in arrays.meta.get("dropped", ())),
    )
