"""Read an official SMPL-family `.pkl` (Python 2 pickle with chumpy objects) without chumpy installed.

The files were written by Python 2 `cPickle` and hold a dict of numpy arrays, a scipy sparse
`J_regressor` and chumpy `Ch` objects (for example `shapedirs`). A plain `chumpy.Ch` pickles as its
instance `__dict__`, whose key `x` holds the ndarray value (chumpy's `Ch.__getstate__` drops only the
weak-reference caches). `_SafeUnpickler` maps every chumpy class to a stand-in that keeps that state and
allows only the few numpy/scipy/builtin constructors such files use, so an unexpected object is refused
instead of executed.
"""
from __future__ import annotations

import functools
import io
import pickle
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from body.arrays import BodyModelFormatError

__all__ = ["ChumpyStandIn", "read_smpl_pkl", "safe_unpickle"]

_NUMPY_NAMES = {"_reconstruct", "ndarray", "dtype", "scalar", "_frombuffer"}
_BUILTIN_NAMES = {"object", "set", "frozenset", "list", "dict", "tuple", "int", "float", "complex", "str",
                  "bytes", "bytearray", "slice", "bool"}
_SPARSE_NAMES = {"csc_matrix", "csr_matrix", "coo_matrix", "csc_array", "csr_array", "coo_array"}


class ChumpyStandIn:
    """Holds a chumpy object's pickled state; `value()` gives its array (plain `Ch` only)."""

    chumpy_class = "chumpy.ch.Ch"

    def __setstate__(self, state: Any) -> None:
        self.state = state

    def value(self, source: str, key: str) -> Any:
        """The stored value: an ndarray, or a scipy sparse matrix left as it is."""
        state = getattr(self, "state", None)
        x = state.get("x") if isinstance(state, dict) else None
        if isinstance(x, ChumpyStandIn):
            return x.value(source, key)
        if x is None:
            raise BodyModelFormatError(
                f"entry '{key}' is a chumpy expression ({self.chumpy_class}) with no stored value; only plain "
                "chumpy arrays can be read without chumpy", path=source)
        return x if hasattr(x, "toarray") else np.asarray(x)


@functools.lru_cache(maxsize=None)
def _stand_in(module: str, name: str) -> type:
    return type(name, (ChumpyStandIn,), {"chumpy_class": f"{module}.{name}"})


class _SafeUnpickler(pickle.Unpickler):
    """Unpickler for model files: chumpy -> stand-ins; numpy arrays, scipy sparse, basic builtins only."""

    def find_class(self, module: str, name: str) -> Any:
        root = module.split(".")[0]
        if root == "chumpy":
            return _stand_in(module, name)
        if root == "numpy" and name in _NUMPY_NAMES:
            return super().find_class(module, name)
        if module.startswith("scipy.sparse") and name in _SPARSE_NAMES:
            import scipy.sparse

            return getattr(scipy.sparse, name)  # old module paths (scipy.sparse.csc) moved; the class did not
        if (module, name) in (("copy_reg", "_reconstructor"), ("copyreg", "_reconstructor"),
                              ("_codecs", "encode")):  # protocol-2 bytes from Python 3 pickle via encode
            return super().find_class(module, name)
        if module in ("__builtin__", "builtins") and name in _BUILTIN_NAMES:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load object {module}.{name}")


def safe_unpickle(fh: BinaryIO, source: str) -> Any:
    """Unpickle with `_SafeUnpickler` (latin1 for Python 2 strings); errors become BodyModelFormatError."""
    try:
        return _SafeUnpickler(fh, encoding="latin1").load()
    except BodyModelFormatError:
        raise
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, ImportError, KeyError,
            IndexError, MemoryError, UnicodeDecodeError, OverflowError) as exc:
        raise BodyModelFormatError(f"cannot read pickle ({type(exc).__name__}: {exc}); the file is damaged, "
                                   "truncated or not an SMPL model", path=source) from None


def read_smpl_pkl(path: Path) -> dict[str, Any]:
    """Raw entries of an SMPL-family pickle: str -> ndarray / scipy sparse / ChumpyStandIn / other values.

    Chumpy values are resolved only when the builder reads them, so an unused chumpy expression in the
    file does not stop the load."""
    source = str(path)
    data = path.read_bytes()
    if not data:
        raise BodyModelFormatError("file is empty", path=source)
    raw = safe_unpickle(io.BytesIO(data), source)
    if not isinstance(raw, dict):
        raise BodyModelFormatError(f"expected a pickled dict of model arrays, found {type(raw).__name__}",
                                   path=source)
    out: dict[str, Any] = {}
    for key, value in raw.items():
        key = key.decode("latin1") if isinstance(key, bytes) else str(key)
        out[key] = value
    return out
