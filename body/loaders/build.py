"""Turn the raw entries of an SMPL-family file (pkl or npz) into validated 24-joint `SMPLArrays`.

Entry names follow SMPL/smplx: v_template (V,3), shapedirs (V,3,S), posedirs (V,3,P) (or smplx's
flattened (P,3V)), J_regressor (J,V) dense or scipy sparse, weights (V,J), kintree_table (2,J), f (F,3).
The built-in default adds joint_names (J,), model_id and meta_json (0-d strings). Every array becomes
float64/int64 here.
"""
from __future__ import annotations

import json
import logging
from typing import Any

import numpy as np

from body.arrays import SMPL_JOINT_NAMES, SMPL_PARENTS, BodyModelFormatError, SMPLArrays
from body.loaders.reduce import SMPLH_JOINT_NAMES, SMPLX_JOINT_NAMES, reduce_to_smpl24
from body.loaders.smpl_pkl import ChumpyStandIn

__all__ = ["build_arrays"]

log = logging.getLogger(__name__)

REQUIRED = ("v_template", "shapedirs", "J_regressor", "weights", "kintree_table", "f")
LAYOUTS = {24: ("smpl", SMPL_JOINT_NAMES), 52: ("smplh", SMPLH_JOINT_NAMES), 55: ("smplx", SMPLX_JOINT_NAMES)}
# SMPL-X keeps expression directions after the shape ones: 300 shape + 100 expression in the 2020
# release, 10 + 10 in the first one (same rule as the smplx package).
_SMPLX_SHAPE_DIMS = ((400, 300), (20, 10))


def _array(raw: dict[str, Any], key: str, source: str, dtype: Any = np.float64) -> np.ndarray:
    value = raw[key]
    if isinstance(value, ChumpyStandIn):
        value = value.value(source, key)
    if hasattr(value, "toarray"):                      # scipy sparse (SMPL's J_regressor)
        value = _sparse_to_dense(value, source, key)
    try:
        arr = np.asarray(value)
        if arr.dtype.kind not in "biuf":
            raise TypeError(f"dtype {arr.dtype}")
        return arr.astype(dtype)
    except (TypeError, ValueError) as exc:
        raise BodyModelFormatError(f"entry '{key}' is not a numeric array ({exc})", path=source) from None


def _sparse_to_dense(value: Any, source: str, key: str) -> np.ndarray:
    """Dense copy of a scipy sparse matrix, also one unpickled from an old scipy (its state may name the
    shape 'shape' instead of '_shape'): rebuilt from its stored arrays."""
    import scipy.sparse as sp

    try:
        return value.toarray()
    except (AttributeError, TypeError, ValueError):
        pass
    d = getattr(value, "__dict__", {})
    shape = d.get("_shape", d.get("shape"))
    fmt = type(value).__name__[:3]
    try:
        if fmt in ("csc", "csr"):
            cls = sp.csc_matrix if fmt == "csc" else sp.csr_matrix
            return cls((d["data"], d["indices"], d["indptr"]), shape=shape).toarray()
        if fmt == "coo":
            return sp.coo_matrix((d["data"], (d["row"], d["col"])), shape=shape).toarray()
    except (KeyError, TypeError, ValueError) as exc:
        raise BodyModelFormatError(f"entry '{key}' is a damaged sparse matrix ({exc})", path=source) from None
    raise BodyModelFormatError(f"entry '{key}' is an unreadable sparse matrix ({type(value).__name__})", path=source)


def _text(raw: dict[str, Any], key: str, source: str) -> str | None:
    if key not in raw:
        return None
    value = raw[key]
    if isinstance(value, np.ndarray) and value.dtype.kind in "US" and value.size == 1:
        value = value.reshape(()).item()
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    if not isinstance(value, str):
        raise BodyModelFormatError(f"entry '{key}' must be a string, found {type(value).__name__}", path=source)
    return value


def _parents(kintree: np.ndarray, source: str) -> np.ndarray:
    """kintree_table (2, J): row 0 parent ids (root: -1 or 2**32 - 1), row 1 joint ids -> parents (J,)."""
    if kintree.ndim != 2 or kintree.shape[0] != 2:
        raise BodyModelFormatError(f"kintree_table has shape {kintree.shape}, expected (2, J)", path=source)
    kt = kintree.astype(np.int64)
    ids = kt[1]
    J = ids.shape[0]
    if sorted(ids.tolist()) != list(range(J)):
        raise BodyModelFormatError("kintree_table row 1 must list the joint ids 0..J-1", path=source)
    order = np.argsort(ids)
    parent_ids = kt[0][order]
    parent_ids[(parent_ids < 0) | (parent_ids >= J)] = -1      # -1 or uint32 -1 marks the root
    return parent_ids


def _posedirs(raw: dict[str, Any], V: int, source: str) -> np.ndarray | None:
    if "posedirs" not in raw:
        return None
    pd = _array(raw, "posedirs", source)
    if pd.ndim == 2 and pd.shape[1] == 3 * V:                  # smplx's in-memory layout (P, 3V)
        pd = pd.reshape(pd.shape[0], V, 3).transpose(1, 2, 0)
    if pd.ndim != 3 or pd.shape[:2] != (V, 3):
        raise BodyModelFormatError(f"posedirs has shape {pd.shape}, expected ({V}, 3, P)", path=source)
    return pd


def build_arrays(raw: dict[str, Any], source: str, fmt: str, model_id: str) -> SMPLArrays:
    """Validated SMPL-24 arrays from raw entries. fmt: "smpl-pkl" / "smplx-npz" / "default"."""
    missing = [k for k in REQUIRED if k not in raw]
    if missing:
        raise BodyModelFormatError(f"not an SMPL-format model: missing {', '.join(missing)}", path=source)
    style = _text(raw, "bs_style", source) if "bs_style" in raw else None
    if style is not None and style != "lbs":
        raise BodyModelFormatError(f"blend skinning style '{style}' is not supported (only 'lbs')", path=source)
    v_template = _array(raw, "v_template", source)
    if v_template.ndim != 2 or v_template.shape[1] != 3:
        raise BodyModelFormatError(f"v_template has shape {v_template.shape}, expected (V, 3)", path=source)
    V = v_template.shape[0]
    shapedirs = _array(raw, "shapedirs", source)
    if shapedirs.ndim == 2 and shapedirs.shape[0] == V * 3:   # some exports flatten (3V, S)
        shapedirs = shapedirs.reshape(V, 3, -1)
    posedirs = _posedirs(raw, V, source)
    J_regressor = _array(raw, "J_regressor", source)
    weights = _array(raw, "weights", source)
    parents = _parents(_array(raw, "kintree_table", source, np.int64), source)
    faces = _array(raw, "f", source, np.int64)
    J = parents.shape[0]
    names_raw = raw.get("joint_names")
    names = tuple(str(n) for n in np.asarray(names_raw).ravel()) if names_raw is not None else None

    meta: dict[str, Any] = {}
    if "meta_json" in raw:
        try:
            meta = json.loads(_text(raw, "meta_json", source) or "{}")
        except json.JSONDecodeError as exc:
            raise BodyModelFormatError(f"meta_json is not valid JSON ({exc})", path=source) from None
    meta.update({"source": source, "format": fmt})

    if J not in LAYOUTS:
        raise BodyModelFormatError(f"has {J} joints; expected 24 (SMPL), 52 (SMPL-H) or 55 (SMPL-X)", path=source)
    layout, default_names = LAYOUTS[J]
    if J == 24 and tuple(int(p) for p in parents) != SMPL_PARENTS:
        raise BodyModelFormatError("has 24 joints but not SMPL's kinematic tree (kintree_table row 0 should be "
                                   f"{list(SMPL_PARENTS)})", path=source)
    if J != 24 or names is None or len(names) != J:   # SMPL-H/X files carry no names; their order is fixed
        names = default_names
    meta["layout"] = layout
    dropped: list[str] = []
    if layout == "smplx" and shapedirs.ndim == 3:
        S = shapedirs.shape[2]
        n_shape = next((n for total, n in _SMPLX_SHAPE_DIMS if S >= total), S)
        if n_shape < S:
            dropped.append(f"{S - n_shape} expression directions (kept {n_shape} shape directions)")
            log.info("%s: dropped %s", source, dropped[-1])
            shapedirs = shapedirs[:, :, :n_shape]
    if posedirs is not None and posedirs.shape[2] != 9 * (J - 1):
        dropped.append(f"posedirs with {posedirs.shape[2]} columns (expected {9 * (J - 1)} for {J} joints)")
        log.info("%s: dropped %s", source, dropped[-1])
        posedirs = None
    if J != 24:
        shape_ok = J_regressor.shape == (J, V) and weights.shape == (V, J)
        if not shape_ok:
            raise BodyModelFormatError(f"J_regressor {J_regressor.shape} / weights {weights.shape} do not match "
                                       f"{J} joints and {V} vertices", path=source)
        red = reduce_to_smpl24(J_regressor, weights, posedirs, parents, names, source)
        J_regressor, weights, posedirs = red.J_regressor, red.weights, red.posedirs
        parents, names = np.array(SMPL_PARENTS, dtype=np.int64), SMPL_JOINT_NAMES
        dropped.extend(red.dropped)
    meta["dropped"] = dropped
    meta.setdefault("licence", "user-supplied model: see the licence it was distributed under")
    arrays = SMPLArrays(
        v_template=v_template, shapedirs=shapedirs, posedirs=posedirs, J_regressor=J_regressor,
        weights=weights, parents=parents, faces=faces, joint_names=names,
        model_id=_text(raw, "model_id", source) or f"{layout}-{model_id}", meta=meta,
    )
    return arrays.validate(source)
