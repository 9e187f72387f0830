"""Invariants of the committed built-in default body model (body/data/anny_smpl24.npz), read with numpy."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from body.arrays import SMPL_JOINT_NAMES, SMPL_PARENTS

NPZ = Path(__file__).resolve().parents[2] / "body" / "data" / "anny_smpl24.npz"
KEYS = {"v_template", "shapedirs", "J_regressor", "weights", "kintree_table", "f", "joint_names", "model_id",
        "meta_json"}


@pytest.fixture(scope="module")
def npz() -> dict[str, np.ndarray]:
    with np.load(NPZ, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


@pytest.fixture(scope="module")
def rest(npz):
    v = npz["v_template"].astype(np.float64)
    return v, npz["J_regressor"].astype(np.float64) @ v


def test_file_is_small_and_has_exactly_the_keys(npz):
    assert NPZ.stat().st_size < 5_000_000
    assert set(npz) - {"posedirs"} == KEYS


def test_shapes_and_dtypes(npz):
    V = npz["v_template"].shape[0]
    assert npz["v_template"].shape == (V, 3) and V > 10_000
    S = npz["shapedirs"].shape[2]
    assert npz["shapedirs"].shape == (V, 3, S) and 10 <= S <= 16
    assert npz["J_regressor"].shape == (24, V)
    assert npz["weights"].shape == (V, 24)
    assert npz["kintree_table"].shape == (2, 24) and npz["kintree_table"].dtype == np.int64
    assert npz["f"].ndim == 2 and npz["f"].shape[1] == 3 and npz["f"].dtype == np.int64
    assert npz["f"].min() == 0 and npz["f"].max() == V - 1
    assert np.unique(npz["f"]).size == V  # every vertex belongs to a triangle (eyes/tongue dropped)
    assert str(npz["model_id"]) == "default-anny-smpl24"
    assert tuple(str(n) for n in npz["joint_names"]) == SMPL_JOINT_NAMES
    kt = npz["kintree_table"]
    assert kt[0, 0] == -1 and tuple(kt[0]) == SMPL_PARENTS and tuple(kt[1]) == tuple(range(24))
    for k in ("v_template", "shapedirs", "J_regressor", "weights"):
        assert np.all(np.isfinite(npz[k]))


def test_weights_and_regressor_are_convex(npz):
    w = npz["weights"].astype(np.float64)
    assert np.all(w >= 0) and np.allclose(w.sum(1), 1.0, atol=1e-5)
    r = npz["J_regressor"].astype(np.float64)
    assert np.all(r >= 0) and np.allclose(r.sum(1), 1.0, atol=1e-5)
    assert (r > 0).sum(1).max() < 400  # sparse: each joint is a blend of nearby skin only


def test_meta_has_provenance_and_licence(npz):
    meta = json.loads(str(npz["meta_json"]))
    assert meta["anny_version"] == "0.6.2"
    assert meta["generator"] == "scripts/make_default_body_model.py"
    assert "Apache License, Version 2.0" in meta["licence"] and "CC0" in meta["licence"]
    kept = meta["variance_kept_cumulative"]
    assert len(kept) == npz["shapedirs"].shape[2] and kept[-1] > 0.99 and np.all(np.diff(kept) > 0)
    assert {"n", "seed", "distribution"} <= set(meta["phenotype_sampling"])


def test_zero_pose_is_left_right_symmetric(rest):
    v, j = rest
    mirrored = v * np.array([-1.0, 1.0, 1.0])
    d, _ = cKDTree(v).query(mirrored)
    assert d.max() < 0.003, f"mirror distance up to {d.max() * 1000:.1f} mm"
    for i, name in enumerate(SMPL_JOINT_NAMES):
        if name.startswith("left_"):
            k = SMPL_JOINT_NAMES.index("right_" + name[5:])
            assert np.allclose(j[i] * [-1, 1, 1], j[k], atol=0.003), name


def test_height_at_beta_zero(rest):
    v, _ = rest
    height = v[:, 1].max() - v[:, 1].min()
    assert 1.6 <= height <= 1.9


def test_beta0_changes_height(npz):
    v = npz["v_template"].astype(np.float64)
    tall = v + 2.0 * npz["shapedirs"][:, :, 0]
    h = lambda x: x[:, 1].max() - x[:, 1].min()  # noqa: E731
    assert h(tall) > h(v) + 0.05


def test_joints_are_in_smpl_order_at_sensible_places(rest):
    v, j = rest
    J = {n: j[i] for i, n in enumerate(SMPL_JOINT_NAMES)}
    # head above neck above spine above pelvis; knees below hips, ankles below knees
    assert J["head"][1] > J["neck"][1] > J["spine3"][1] > J["spine2"][1] > J["spine1"][1] > J["pelvis"][1]
    for s in ("left", "right"):
        assert J[f"{s}_hip"][1] > J[f"{s}_knee"][1] > J[f"{s}_ankle"][1] > v[:, 1].min()
        assert J[f"{s}_foot"][2] > J[f"{s}_ankle"][2] + 0.05  # the foot points forward (+Z)
    for name in SMPL_JOINT_NAMES:
        if name.startswith("left_"):
            assert J[name][0] > 0.01 and J["right_" + name[5:]][0] < -0.01, name
    # T-pose: wrists at shoulder height and far out to the side, elbows on the line between
    for s in ("left", "right"):
        sh, el, wr = J[f"{s}_shoulder"], J[f"{s}_elbow"], J[f"{s}_wrist"]
        assert abs(wr[1] - sh[1]) < 0.04 and abs(el[1] - sh[1]) < 0.04
        assert abs(wr[0]) > abs(sh[0]) + 0.4
        assert abs(wr[2] - sh[2]) < 0.04
    # every joint inside the body's bounding box
    assert np.all(j.min(0) > v.min(0)) and np.all(j.max(0) < v.max(0))


def test_palms_face_down_and_body_faces_forward(rest):
    v, j = rest
    # the nose (most forward point of the head) is in front of the head joint
    head = np.flatnonzero(v[:, 1] > j[SMPL_JOINT_NAMES.index("neck")][1] + 0.05)
    assert v[head[np.argmax(v[head, 2])], 2] > j[SMPL_JOINT_NAMES.index("head")][2] + 0.05
    # the hand is flat: thinner vertically than front-to-back around the hand joint
    for s in ("left", "right"):
        hj = j[SMPL_JOINT_NAMES.index(f"{s}_hand")]
        near = v[np.linalg.norm(v - hj, axis=1) < 0.04]
        extent = near.max(0) - near.min(0)
        assert extent[1] < extent[2], f"{s} hand is not palm-down: extent {extent}"


def test_loads_through_the_body_package():
    body = pytest.importorskip("body")
    arrays = body.load_body_arrays("default")
    arrays.validate()
    assert arrays.model_id == "default-anny-smpl24" and arrays.num_joints == 24
