"""Read an smplx-style `.npz` body model (SMPL, SMPL-H, SMPL-X or the built-in default) into raw entries.

Loaded with `allow_pickle=False`. Object entries are skipped, except a pickled scipy sparse
`J_regressor`, which is read with the restricted unpickler of `smpl_pkl` (never plain pickle).
"""
from __future__ import annotations

import io
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from body.arrays import BodyModelFormatError
from body.loaders.smpl_pkl import safe_unpickle

__all__ = ["read_npz"]

# Object entries worth reading through the restricted unpickler; others (landmark dicts...) are unused.
_PICKLED_KEYS = {"J_regressor"}


def _read_pickled_member(zf: zipfile.ZipFile, key: str, source: str) -> Any:
    with zf.open(f"{key}.npy") as fh:
        buf = io.BytesIO(fh.read())
    version = np.lib.format.read_magic(buf)
    if version == (1, 0):
        np.lib.format.read_array_header_1_0(buf)
    else:
        np.lib.format.read_array_header_2_0(buf)
    value = safe_unpickle(buf, source)
    if isinstance(value, np.ndarray) and value.dtype == object and value.size == 1:
        value = value.reshape(()).item()
    return value


def read_npz(path: Path) -> dict[str, Any]:
    """All numeric/string entries of the archive (str -> ndarray), plus a pickled sparse J_regressor."""
    source = str(path)
    if not zipfile.is_zipfile(path):
        raise BodyModelFormatError("not an .npz archive (no zip structure); the file is damaged, truncated or "
                                   "of another type", path=source)
    out: dict[str, Any] = {}
    try:
        with np.load(path, allow_pickle=False) as npz:
            for key in npz.files:
                try:
                    out[key] = npz[key]
                except ValueError as exc:
                    if "allow_pickle" not in str(exc):
                        raise
                    if key in _PICKLED_KEYS:
                        with zipfile.ZipFile(path) as zf:
                            out[key] = _read_pickled_member(zf, key, source)
    except BodyModelFormatError:
        raise
    except (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError, KeyError) as exc:
        raise BodyModelFormatError(f"cannot read .npz ({type(exc).__name__}: {exc}); the file is damaged or "
                                   "truncated", path=source) from None
    return out
