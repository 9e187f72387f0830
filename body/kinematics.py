"""The body evaluated only where the markers are: forward kinematics and the analytic LBS Jacobian.

A `MarkerRig` is an SMPL-format model with fixed shape and fixed latent markers, reduced to what the
solver needs: the rest joints, each marker's rest position and its few skinning weights. Evaluating it
costs O(frames x markers x bones-per-marker); the Jacobian costs O(frames x markers x joints-above-it).

Jacobian (exact at a zero increment): the pose state is a rotation matrix per joint and an increment
`d_j` (3,) composes on the right, `R_j <- R_j exp(d_j)`. In world axes that is a rotation by
`w = Rw_j d_j` about the joint's world position `p_j`, so a skinned marker `x = sum_b w_b y_b` moves by
`w x sum_{b in subtree(j)} w_b (y_b - p_j)`, i.e. dx/dd_j = -[c_j]_x Rw_j with
`c_j = sum_{b in subtree(j)} w_b (y_b - p_j)`. Pose blend shapes are evaluated in the forward pass but
left out of the Jacobian (their derivative is small; the solver stays a Gauss-Newton on the exact residual).
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from body.arrays import SMPLArrays

__all__ = ["MarkerRig", "BodyShape", "ancestry", "build_marker_rig", "chain_transforms", "vertex_normals",
           "WEIGHT_CUTOFF"]

WEIGHT_CUTOFF = 1e-3  # skinning weights under this are dropped (and the rest renormalized) for markers


def ancestry(parents: np.ndarray) -> np.ndarray:
    """(J, J) bool: A[a, b] is True when a is b or one of b's ancestors."""
    J = len(parents)
    A = np.eye(J, dtype=bool)
    for b in range(J):
        p = parents[b]
        while p >= 0:
            A[p, b] = True
            p = parents[p]
    return A


# model -> {S: (joints_template, joints_dirs, ancestry)}, read-only; no reference back to the model, so an
# entry goes with its model
_SHAPES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


@dataclass(frozen=True, eq=False)
class BodyShape:
    """Shape-dependent pieces of a model, precomputed once: rest joints and vertices as linear maps of betas."""

    model: SMPLArrays
    num_betas: int
    joints_template: np.ndarray   # (J, 3) metres
    joints_dirs: np.ndarray       # (J, 3, S)
    ancestry: np.ndarray          # (J, J) bool

    @classmethod
    def from_model(cls, model: SMPLArrays, num_betas: int | None = None) -> "BodyShape":
        """The shape maps of `model` with its first `num_betas` betas; built once per model object and S (the
        joint-regressor contraction costs ~16 ms: a process that fits subject after subject pays it once)."""
        S = model.num_betas if num_betas is None else min(int(num_betas), model.num_betas)
        per_model = _SHAPES.setdefault(model, {})
        if S not in per_model:
            jt = model.J_regressor @ model.v_template
            jd = np.einsum("jv,vcs->jcs", model.J_regressor, model.shapedirs[:, :, :S])
            maps = (jt, jd, ancestry(np.asarray(model.parents)))
            for a in maps:
                a.flags.writeable = False  # shared by every BodyShape of this model
            per_model[S] = maps
        return cls(model, S, *per_model[S])

    def rest_joints(self, betas: np.ndarray) -> np.ndarray:
        """(J, 3) rest joint positions for betas (S,)."""
        return self.joints_template + self.joints_dirs @ betas

    def rest_vertices(self, betas: np.ndarray, ids: np.ndarray | slice = slice(None)) -> np.ndarray:
        """(N, 3) shaped rest vertices (all or `ids`)."""
        m = self.model
        return m.v_template[ids] + m.shapedirs[ids, :, : self.num_betas] @ betas

    def vertex_normals(self, betas: np.ndarray) -> np.ndarray:
        """(V, 3) unit vertex normals of the shaped rest mesh (see `vertex_normals`)."""
        return vertex_normals(self.rest_vertices(betas), self.model.faces)

    def height(self, betas: np.ndarray) -> float:
        """Rest-pose height for betas (S,), metres: the vertical (Y) extent of the shaped rest mesh."""
        v = self.rest_vertices(betas)
        return float(v[:, 1].max() - v[:, 1].min())


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) vertices, (F, 3) faces -> (V, 3) unit area-weighted vertex normals (outward for CCW faces; zero
    for a vertex in no face). numpy twin of `body.model.vertex_normals`."""
    v = np.asarray(vertices)
    f = np.asarray(faces)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(norm > 0, norm, 1.0)


@dataclass(frozen=True, eq=False)
class MarkerRig:
    """M markers on a posable body of J joints (fixed betas and marker placement).

    parents: (J,); rest_joints: (J, 3) m; points: (M, 3) m, rest-pose marker positions;
    bones/bone_w: (M, K) the marker's skinning bones and weights (zero-padded); posedirs: (M, 3, 9(J-1)) or None;
    groups: markers sharing one set of active joints (joints whose rotation moves them), for the Jacobian.
    """

    parents: np.ndarray
    rest_joints: np.ndarray
    points: np.ndarray
    bones: np.ndarray
    bone_w: np.ndarray
    posedirs: np.ndarray | None
    groups: tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]  # (marker ids, active joints, coef (m, A, K))
    neighbors: np.ndarray | None = None  # (M, M) float 0/1: markers on the same or an adjacent segment (not self)

    @property
    def num_joints(self) -> int:
        return int(len(self.parents))

    @property
    def num_markers(self) -> int:
        return int(self.points.shape[0])

    def forward(self, R: np.ndarray, trans: np.ndarray, *, with_bones: bool = False):
        """Markers for local rotations R (B, J, 3, 3) and trans (B, 3): x (B, M, 3) metres, world.

        with_bones also returns (Rw (B,J,3,3), pw (B,J,3), y (B,M,K,3)) for the Jacobian.
        """
        Rw, pw = chain_transforms(R, self.parents, self.rest_joints)
        P = np.broadcast_to(self.points, (R.shape[0],) + self.points.shape)
        if self.posedirs is not None:
            feat = (R[:, 1:] - np.eye(3)).reshape(R.shape[0], -1)
            P = P + np.einsum("mcp,bp->bmc", self.posedirs, feat)
        Rk = Rw[:, self.bones]                                        # (B, M, K, 3, 3)
        local = P[:, :, None, :] - self.rest_joints[self.bones]       # (B, M, K, 3)
        y = np.einsum("bmkij,bmkj->bmki", Rk, local) + pw[:, self.bones]
        x = np.einsum("mk,bmki->bmi", self.bone_w, y) + trans[:, None, :]
        if with_bones:
            return x, (Rw, pw, y)
        return x

    def jacobian_blocks(self, bones_state):
        """Per group: (marker ids (m,), unknown ids (3A+3,), Jac (B, m, 3, 3A+3)); trans columns last (72..74)."""
        Rw, pw, y = bones_state
        B = Rw.shape[0]
        J = self.num_joints
        out = []
        for mids, act, coef in self.groups:
            yg = y[:, mids]                                           # (B, m, K, 3)
            S = np.einsum("mak,bmkc->bmac", coef, yg)                 # (B, m, A, 3)
            W = coef.sum(axis=2)                                      # (m, A)
            c = S - W[None, :, :, None] * pw[:, None, act, :]        # (B, m, A, 3)
            Ra = Rw[:, None, act]                                     # (B, 1, A, 3xyz, 3i): columns = axes
            cx, cy, cz = (c[..., k, None] for k in range(3))          # (B, m, A, 1)
            ax, ay, az = Ra[..., 0, :], Ra[..., 1, :], Ra[..., 2, :]   # (B, 1, A, 3i)
            jac = np.stack([ay * cz - az * cy, az * cx - ax * cz, ax * cy - ay * cx], axis=2)  # axis_i x c
            jac = jac.reshape(B, len(mids), 3, 3 * len(act))
            eye = np.broadcast_to(np.eye(3), (B, len(mids), 3, 3))
            jac = np.concatenate([jac, eye], axis=3)
            ids = np.concatenate([(3 * act[:, None] + np.arange(3)).ravel(), 3 * J + np.arange(3)])
            out.append((mids, ids, jac))
        return out


def _depth_levels(parents: np.ndarray) -> list[np.ndarray]:
    depth = np.zeros(len(parents), dtype=np.int64)
    for j in range(1, len(parents)):
        depth[j] = depth[parents[j]] + 1
    return [np.flatnonzero(depth == d) for d in range(1, int(depth.max()) + 1)]


_LEVELS: dict[bytes, list[np.ndarray]] = {}


def chain_transforms(R: np.ndarray, parents: np.ndarray, rest_joints: np.ndarray):
    """World rotations (B, J, 3, 3) and joint positions (B, J, 3) for local rotations R (B, J, 3, 3), root at rest.

    Joints of one tree depth are composed together (about 9 steps for SMPL instead of 23).
    """
    B, J = R.shape[:2]
    key = np.asarray(parents).tobytes()
    levels = _LEVELS.get(key)
    if levels is None:
        levels = _LEVELS.setdefault(key, _depth_levels(np.asarray(parents)))
    Rw = np.empty_like(R)
    pw = np.empty((B, J, 3))
    Rw[:, 0] = R[:, 0]
    pw[:, 0] = rest_joints[0]
    for js in levels:
        ps = parents[js]
        Rp = Rw[:, ps]
        Rw[:, js] = Rp @ R[:, js]
        pw[:, js] = np.einsum("bjik,jk->bji", Rp, rest_joints[js] - rest_joints[ps]) + pw[:, ps]
    return Rw, pw


def build_marker_rig(shape: BodyShape, betas: np.ndarray, anchors: np.ndarray, points: np.ndarray, *,
                     weight_cutoff: float = WEIGHT_CUTOFF) -> MarkerRig:
    """A rig for markers at rest positions `points` (M, 3) m, skinned like their `anchors` (M,) vertices
    (weights under `weight_cutoff` dropped, the rest renormalised to sum 1)."""
    model = shape.model
    W = np.asarray(model.weights)[anchors].copy()
    W[W < weight_cutoff] = 0.0
    W /= W.sum(axis=1, keepdims=True)
    K = max(1, int((W > 0).sum(axis=1).max()))
    order = np.argsort(-W, axis=1)[:, :K]
    bone_w = np.take_along_axis(W, order, axis=1)
    bones = np.where(bone_w > 0, order, 0)
    anc = shape.ancestry
    # Active joints of a marker: every joint that is one of its bones or an ancestor of one.
    active = np.zeros((len(anchors), anc.shape[0]), dtype=bool)
    for k in range(K):
        active |= np.where(bone_w[:, k:k + 1] > 0, anc[:, bones[:, k]].T, False)
    # Group markers by active joints; a set contained in a bigger one joins it (its extra columns are zero),
    # so there are only about as many groups as kinematic chains and few array calls per iteration.
    # dict.fromkeys, not a set: first-seen (marker) order breaks ties, so the groups and their summation order
    # do not depend on PYTHONHASHSEED (bytes hash is randomised per process).
    sets = sorted(dict.fromkeys(active[m].tobytes() for m in range(len(anchors))),
                  key=lambda k: -np.frombuffer(k, bool).sum())
    owners: list[np.ndarray] = []
    assign = {}
    for key in sets:
        a = np.frombuffer(key, dtype=bool)
        for gi, sup in enumerate(owners):
            if np.all(sup[a]):
                assign[key] = gi
                break
        else:
            owners.append(a.copy())
            assign[key] = len(owners) - 1
    members = [[] for _ in owners]
    for m in range(len(anchors)):
        members[assign[active[m].tobytes()]].append(m)
    groups = []
    for sup, mids in zip(owners, members):
        mids = np.array(mids)
        act = np.flatnonzero(sup)
        coef = anc[act][:, bones[mids]].transpose(1, 0, 2) * bone_w[mids][:, None, :]  # (m, A, K)
        groups.append((mids, act, coef.astype(np.float64)))
    posedirs = None
    if model.posedirs is not None:
        posedirs = np.asarray(model.posedirs)[anchors]
    # Segment neighbours: the dominant bone is the same, or one is the other's parent.
    par = np.asarray(model.parents)
    dom = bones[:, 0]
    pd = np.where(par[dom] >= 0, par[dom], dom)
    nb = (dom[:, None] == dom[None]) | (pd[:, None] == dom[None]) | (dom[:, None] == pd[None])
    np.fill_diagonal(nb, False)
    return MarkerRig(par, shape.rest_joints(betas), np.asarray(points, dtype=np.float64),
                     bones, bone_w, posedirs, tuple(groups), nb.astype(np.float64))
