"""Load SMPL-format body models: the built-in default, official SMPL `.pkl` files, smplx-style `.npz` files.

`load_body_arrays(spec)` returns validated 24-joint `SMPLArrays` (SMPL-H / SMPL-X files are reduced to
SMPL's 24 joints; what was dropped is listed in `meta["dropped"]` and logged); `load_body_model` wraps
them in a `BodyModel`. `spec` is "default" or a path. Every problem with the file is a one-line
`BodyModelFormatError` naming it; a missing file is a `MissingFileError`, a missing default a
`NotFoundError`. Loaded arrays are cached per file (path, size, mtime) and read-only.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from body.arrays import BodyModelFormatError, SMPLArrays
from body.loaders.build import build_arrays
from body.loaders.smpl_pkl import read_smpl_pkl
from body.loaders.smplx_npz import read_npz
from core.errors import MissingFileError, NotFoundError, UserInputError

__all__ = ["DEFAULT_MODEL_PATH", "load_body_arrays", "load_body_model", "truncate_betas"]

DEFAULT_MODEL_PATH = Path(__file__).resolve().parents[1] / "data" / "anny_smpl24.npz"
_CACHE: dict[tuple[str, int, int], SMPLArrays] = {}


def _resolve(spec: str | Path) -> tuple[Path, str]:
    if isinstance(spec, str) and spec == "default":
        if not DEFAULT_MODEL_PATH.is_file():
            raise NotFoundError("the built-in default body model is not installed", path=DEFAULT_MODEL_PATH,
                                hint="run 'make default-body-model' or pass --body-model PATH")
        return DEFAULT_MODEL_PATH, "default"
    path = Path(spec).expanduser()
    if not path.exists():
        raise MissingFileError("body model file not found", path=path,
                               hint="pass 'default' or the path of an SMPL .pkl / smplx .npz file")
    if not path.is_file():
        raise BodyModelFormatError("is not a file (expected an SMPL .pkl or smplx .npz)", path=path)
    suffix = path.suffix.lower()
    if suffix not in (".pkl", ".npz"):
        raise BodyModelFormatError(f"unsupported body-model file type '{path.suffix}' (expected .pkl or .npz)",
                                   path=path)
    return path, "smpl-pkl" if suffix == ".pkl" else "smplx-npz"


def load_body_arrays(spec: str | Path = "default") -> SMPLArrays:
    """Read and validate a body model. spec: "default" (the built-in Anny-derived model) or a file path."""
    path, fmt = _resolve(spec)
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if key in _CACHE:
        return _CACHE[key]
    try:
        raw = read_smpl_pkl(path) if fmt == "smpl-pkl" else read_npz(path)
    except PermissionError as exc:
        raise MissingFileError(f"cannot read body model file ({exc.strerror})", path=path) from None
    arrays = build_arrays(raw, str(path), fmt, model_id=path.stem)
    for name in ("v_template", "shapedirs", "posedirs", "J_regressor", "weights", "parents", "faces"):
        arr = getattr(arrays, name)
        if isinstance(arr, np.ndarray):
            arr.flags.writeable = False               # shared through the cache
    _CACHE[key] = arrays
    return arrays


def truncate_betas(arrays: SMPLArrays, num_betas: int) -> SMPLArrays:
    """The same model with only its first `num_betas` shape directions (its digest changes accordingly)."""
    if not 1 <= num_betas <= arrays.num_betas:
        raise UserInputError(f"num_betas must lie in 1..{arrays.num_betas} for {arrays.model_id}, got {num_betas}")
    if num_betas == arrays.num_betas:
        return arrays
    meta = {**arrays.meta, "dropped": [*arrays.meta.get("dropped", ()),
                                       f"shape directions {num_betas + 1}..{arrays.num_betas} (num_betas={num_betas})"]}
    return replace(arrays, shapedirs=arrays.shapedirs[:, :, :num_betas], meta=meta)


def load_body_model(spec: str | Path = "default", dtype=None, device="cpu", num_betas: int | None = None):
    """`BodyModel` (torch module) for `spec`; dtype defaults to torch.float32.

    num_betas: keep only the first shape directions (SMPL 1.1 files carry 300; fits often use 10-16)."""
    import torch

    from body.model import BodyModel

    arrays = load_body_arrays(spec)
    if num_betas is not None:
        arrays = truncate_betas(arrays, num_betas)
    return BodyModel(arrays, dtype=torch.float32 if dtype is None else dtype, device=device)
