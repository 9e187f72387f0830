"""`BodyModel`: a torch module over one SMPL-format model; it registers buffers and calls `body.lbs.lbs`.

`BodyModel.subset(vertex_ids)` gives a `SubsetBodyModel` that evaluates only the chosen vertices (the
marker vertices of a fit): it keeps just their rows of the template, blend shapes and weights, and gets
the joints from precomputed joint shape directions, so its cost does not grow with the mesh size.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Sequence

import numpy as np
import torch
from torch import Tensor

from body.arrays import SMPLArrays
from body.lbs import lbs, rest_joints, blend_shapes

__all__ = ["BodyModel", "BodyOutput", "SubsetBodyModel", "vertex_normals"]


@dataclass(frozen=True)
class BodyOutput:
    """A posed body. B batch, V vertices (or the subset's M), J joints; metres, world frame, Y up.

    vertices:   (B, V, 3) posed vertices.
    joints:     (B, J, 3) posed joint positions (trans included).
    transforms: (B, J, 4, 4) world transform of each joint (rotation | position).
    normals:    (B, V, 3) unit outward vertex normals, only from `subset(..., with_normals=True)`, else None.
    """

    vertices: Tensor
    joints: Tensor
    transforms: Tensor
    normals: Tensor | None = None


def vertex_normals(vertices: Tensor, faces: Tensor) -> Tensor:
    """Unit outward normals (B, N, 3) of vertices (B, N, 3) over faces (F, 3) int64 (counter-clockwise seen
    from outside): the area-weighted sum of the incident faces' normals. A vertex in no face gets (0, 0, 0)."""
    v0, v1, v2 = vertices[:, faces[:, 0]], vertices[:, faces[:, 1]], vertices[:, faces[:, 2]]
    face_n = torch.linalg.cross(v1 - v0, v2 - v0)                      # (B, F, 3), length = 2 * area
    normals = torch.zeros_like(vertices)
    for k in range(3):
        normals = normals.index_add(1, faces[:, k], face_n)
    return normals / normals.norm(dim=-1, keepdim=True).clamp_min(1e-12)


class _Evaluator(torch.nn.Module):
    """Shared buffers and forward of the full and the subset model (rows = the vertices evaluated)."""

    v_template: Tensor
    shapedirs: Tensor
    posedirs: Tensor | None
    weights: Tensor
    joint_template: Tensor
    joint_shapedirs: Tensor

    def _init_buffers(self, rows: dict[str, Tensor | None], parents: Sequence[int]) -> None:
        for name, value in rows.items():
            self.register_buffer(name, value)
        self._parents = tuple(int(p) for p in parents)

    @property
    def parents(self) -> tuple[int, ...]:
        """(J,) parent index per joint, -1 for the root."""
        return self._parents

    @property
    def num_betas(self) -> int:
        return int(self.shapedirs.shape[-1])

    @property
    def num_joints(self) -> int:
        return len(self._parents)

    @property
    def dtype(self) -> torch.dtype:
        return self.v_template.dtype

    @property
    def device(self) -> torch.device:
        return self.v_template.device

    def _inputs(self, poses: Tensor, betas: Tensor | None, trans: Tensor | None) -> tuple[Tensor, Tensor, Tensor]:
        J = self.num_joints
        if poses.ndim != 3 or poses.shape[1:] != (J, 3):
            raise ValueError(f"poses must have shape (B, {J}, 3) (axis-angle per joint), got {tuple(poses.shape)}")
        B = poses.shape[0]
        for name, x in (("poses", poses), ("betas", betas), ("trans", trans)):
            if x is not None and x.dtype != self.dtype:
                raise TypeError(f"{name} are {x.dtype} but the model is {self.dtype}; convert one (model.to(dtype))")
        if betas is None:
            betas = poses.new_zeros(B, self.num_betas)
        if betas.ndim != 2 or betas.shape[0] != B or betas.shape[1] > self.num_betas:
            raise ValueError(f"betas must have shape ({B}, S) with S <= {self.num_betas}, got {tuple(betas.shape)}")
        if trans is None:
            trans = poses.new_zeros(B, 3)
        if trans.shape != (B, 3):
            raise ValueError(f"trans must have shape ({B}, 3), got {tuple(trans.shape)}")
        return poses, betas, trans

    def forward(self, poses: Tensor, betas: Tensor | None = None, trans: Tensor | None = None) -> BodyOutput:
        """poses: (B, J, 3) rotvec, radians; betas: (B, S') with S' <= num_betas (missing ones are zero),
        default zeros; trans: (B, 3) metres, default zeros. Inputs must share the model's dtype and device."""
        poses, betas, trans = self._inputs(poses, betas, trans)
        out = lbs(poses, betas, trans, self.v_template, self.shapedirs, self.posedirs, self.joint_template,
                  self.joint_shapedirs, self.weights, self._parents)
        return BodyOutput(vertices=out.vertices, joints=out.joints, transforms=out.transforms)

    def rest_joints(self, betas: Tensor) -> Tensor:
        """Zero-pose joints (no translation) for betas (B, S') or (S',) -> (B, J, 3) or (J, 3), metres."""
        single = betas.ndim == 1
        joints = rest_joints(betas[None] if single else betas, self.joint_template, self.joint_shapedirs)
        return joints[0] if single else joints


class SubsetBodyModel(_Evaluator):
    """The body model evaluated at M chosen vertices only. Build it with `BodyModel.subset(vertex_ids)`.

    forward() returns vertices (B, M, 3) in the order of `vertex_ids` and the same joints as the full model;
    with_normals=True also evaluates the faces around each chosen vertex (its one-ring, a few hundred
    vertices for ~50 markers) and returns their normals, equal to the full mesh's vertex normals there.
    """

    def __init__(self, model: "BodyModel", vertex_ids: Sequence[int] | np.ndarray | Tensor,
                 with_normals: bool = False):
        super().__init__()
        ids_np = np.asarray(vertex_ids.cpu() if isinstance(vertex_ids, Tensor) else vertex_ids, dtype=np.int64)
        if ids_np.ndim != 1 or ids_np.size == 0:
            raise ValueError(f"vertex_ids must be a non-empty 1-D list of vertex indices, got shape {ids_np.shape}")
        if ids_np.min() < 0 or ids_np.max() >= model.num_vertices:
            raise ValueError(f"vertex_ids must lie in 0..{model.num_vertices - 1}")
        self.num_outputs = int(ids_np.size)
        rows_np, local_faces, normal_index = ids_np, None, None
        if with_normals:
            faces = model.faces.cpu().numpy()
            ring = faces[np.isin(faces, ids_np).any(axis=1)]               # faces touching a chosen vertex
            extra = np.setdiff1d(np.unique(ring), ids_np)
            rows_np = np.concatenate([ids_np, extra])
            first = {}
            for i, v in enumerate(rows_np.tolist()):
                first.setdefault(v, i)                                     # duplicates share one row's normal
            local_faces = torch.as_tensor(np.vectorize(first.__getitem__)(ring).reshape(-1, 3), dtype=torch.int64)
            normal_index = torch.as_tensor([first[v] for v in ids_np.tolist()], dtype=torch.int64)
        rows = torch.as_tensor(rows_np).to(model.device)
        buffers = {
            "vertex_ids": torch.as_tensor(ids_np).to(model.device),
            "v_template": model.v_template[rows].clone(),
            "shapedirs": model.shapedirs[rows].clone(),
            "posedirs": None if model.posedirs is None else model.posedirs[rows].clone(),
            "weights": model.weights[rows].clone(),
            "joint_template": model.joint_template.clone(),
            "joint_shapedirs": model.joint_shapedirs.clone(),
            "local_faces": None if local_faces is None else local_faces.to(model.device),
            "normal_index": None if normal_index is None else normal_index.to(model.device),
        }
        self._init_buffers(buffers, model.parents)

    def forward(self, poses: Tensor, betas: Tensor | None = None, trans: Tensor | None = None) -> BodyOutput:
        """As `BodyModel.forward`, at the chosen vertices: vertices (B, M, 3), normals (B, M, 3) or None."""
        out = super().forward(poses, betas, trans)
        if self.local_faces is None:
            return out
        normals = vertex_normals(out.vertices, self.local_faces)[:, self.normal_index]
        return BodyOutput(vertices=out.vertices[:, : self.num_outputs], joints=out.joints,
                          transforms=out.transforms, normals=normals)


class BodyModel(_Evaluator):
    """An SMPL-format body model as a torch module (buffers only, no parameters).

    arrays: the model (`SMPLArrays`, float64 numpy); dtype/device: of the buffers (`.to()` works as usual).
    """

    faces: Tensor
    J_regressor: Tensor

    def __init__(self, arrays: SMPLArrays, dtype: torch.dtype = torch.float32,
                 device: torch.device | str | None = None):
        super().__init__()
        self._arrays = arrays

        def t(a: np.ndarray) -> Tensor:
            return torch.tensor(np.asarray(a), dtype=dtype, device=device)  # a copy: arrays may be read-only

        J_regressor = arrays.J_regressor
        J_regressor = np.asarray(J_regressor.toarray() if hasattr(J_regressor, "toarray") else J_regressor,
                                 dtype=np.float64)            # dense or scipy sparse
        rows = {
            "v_template": t(arrays.v_template),
            "shapedirs": t(arrays.shapedirs),
            "posedirs": None if arrays.posedirs is None else t(arrays.posedirs),
            "weights": t(arrays.weights),
            # Joints are linear in betas: precompute J_regressor @ template / shapedirs once, in float64.
            "joint_template": t(J_regressor @ arrays.v_template),
            "joint_shapedirs": t(np.einsum("jv,vks->jks", J_regressor, arrays.shapedirs)),
            "J_regressor": t(J_regressor),
            "faces": torch.tensor(np.asarray(arrays.faces), dtype=torch.int64, device=device),
        }
        self._init_buffers(rows, arrays.parents)

    # -- identity ------------------------------------------------------------------------------------
    @property
    def arrays(self) -> SMPLArrays:
        """The SMPLArrays this model was built from (float64 numpy, unchanged)."""
        return self._arrays

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._arrays.joint_names

    @property
    def model_id(self) -> str:
        return self._arrays.model_id

    @cached_property
    def digest(self) -> str:
        """sha256 of the model arrays (`SMPLArrays.digest`), computed once."""
        return self._arrays.digest

    @property
    def num_vertices(self) -> int:
        return int(self.v_template.shape[0])

    @property
    def has_pose_blend_shapes(self) -> bool:
        return self.posedirs is not None

    # -- geometry ------------------------------------------------------------------------------------
    def subset(self, vertex_ids: Sequence[int] | np.ndarray | Tensor, with_normals: bool = False) -> SubsetBodyModel:
        """A model that evaluates only `vertex_ids` (M,); matches the full forward at those vertices.
        with_normals: also return their vertex normals (for markers placed off the skin along the normal)."""
        return SubsetBodyModel(self, vertex_ids, with_normals=with_normals)

    def shaped_vertices(self, betas: Tensor) -> Tensor:
        """Zero-pose vertices for betas (B, S') -> (B, V, 3), metres (the template plus shape offsets)."""
        return self.v_template + blend_shapes(betas, self.shapedirs)

    def height(self, betas: Tensor | None = None) -> Tensor:
        """Standing height at zero pose (vertical extent, Y), metres: betas (B, S') -> (B,); (S',) or None -> 0-d."""
        if betas is None:
            betas = self.v_template.new_zeros(self.num_betas)
        single = betas.ndim == 1
        y = self.shaped_vertices(betas[None] if single else betas)[..., 1]
        h = y.amax(dim=1) - y.amin(dim=1)
        return h[0] if single else h

    def vertex_normals(self, vertices: Tensor) -> Tensor:
        """Unit outward normals (B, V, 3) of posed vertices (B, V, 3): area-weighted sum of face normals."""
        return vertex_normals(vertices, self.faces)

    def extra_repr(self) -> str:
        return (f"model_id={self.model_id!r}, vertices={self.num_vertices}, joints={self.num_joints}, "
                f"betas={self.num_betas}, pose_blend_shapes={self.has_pose_blend_shapes}, dtype={self.dtype}")
