"""Checkpoints: model + optimizer + RNG-free training position, with the prior and body model they need.

A checkpoint (torch.save of a dict, written atomically) records `format = "sportscap-checkpoint"`,
`format_version`, the training config, the step and epoch reached, the prior tables with their identity
(name@version, digest, representation, mode, classes) and the body model's id and digest, so that
`check_identity` can refuse a different prior or body model with a one-line error.

A run folder may come from anywhere, and unpickling can run any code: checkpoints hold only tensors and plain
values (numpy arrays are saved as tensors) and are read with `torch.load(weights_only=True)`; the one thing
allowed beyond that is numpy's array reconstruction, for checkpoints written before arrays became tensors.
"""
from __future__ import annotations

import collections
import contextlib
import pickle
import re
import zipfile
from pathlib import Path

from core.atomic import atomic_path
from core.errors import newer_version_error
from trainer.errors import CheckpointMismatchError, MissingFileError, TrainerError
from trainer.errors import CheckpointVersionError

__all__ = ["FORMAT", "FORMAT_VERSION", "check_identity", "load_checkpoint", "save_checkpoint"]

FORMAT = "sportscap-checkpoint"
FORMAT_VERSION = 1
# what the trainer and `infer` read from every checkpoint
REQUIRED = ("model", "optimizer", "step", "epoch", "history", "best", "config", "prior", "body_model",
            "dataset_digest", "image_size", "baseline")


def _plain(obj):
    """numpy arrays -> tensors and numpy scalars -> Python numbers, through dicts, lists and tuples."""
    import numpy as np
    import torch

    if isinstance(obj, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(obj))
    if isinstance(obj, np.generic):
        return obj.item()
    if type(obj) in (dict, collections.OrderedDict):
        return type(obj)((k, _plain(v)) for k, v in obj.items())
    if type(obj) in (list, tuple):
        return type(obj)(_plain(v) for v in obj)
    return obj


def save_checkpoint(path: str | Path, state: dict) -> Path:
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        torch.save(_plain(dict(state, format=FORMAT, format_version=FORMAT_VERSION)), tmp)
    return path


def _numpy_arrays_allowed():
    """Allow numpy's array reconstruction (older checkpoints hold numpy arrays) on top of weights_only: numeric
    and bool dtypes only (an object array would unpickle arbitrary values)."""
    import numpy as np
    import torch

    safe = getattr(torch.serialization, "safe_globals", None)  # torch >= 2.5
    if safe is None:
        return contextlib.nullcontext()
    try:
        from numpy._core.multiarray import _reconstruct
    except ImportError:  # numpy < 2
        from numpy.core.multiarray import _reconstruct
    kinds = [type(np.dtype(t)) for t in (np.float32, np.float64, np.int64, np.int32, np.bool_)]
    return safe([_reconstruct, np.ndarray, np.dtype, *kinds])


def load_checkpoint(path: str | Path, map_location: str = "cpu") -> dict:
    """Read a checkpoint without running anything in it: tensors and plain values only, else TrainerError."""
    import torch

    path = Path(path)
    if not path.exists():
        raise MissingFileError("checkpoint not found", path=path, hint="train a run first with 'sportscap train'")
    if not zipfile.is_zipfile(path):  # torch.save writes zip archives; never hand anything else to a reader
        raise TrainerError("not a readable checkpoint (not a torch zip archive)", path=path)
    try:
        with _numpy_arrays_allowed():
            ck = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many types for damaged files
        text = " ".join(str(exc).split())
        found = re.search(r"GLOBAL ([\w.]+)|but got <class '([\w.]+)'>", text)
        if isinstance(exc, pickle.UnpicklingError) and found:
            # weights_only met a callable or class beyond the allow-list: refuse, name it, run nothing
            raise TrainerError(f"refusing to load: the checkpoint holds objects other than tensors and plain values "
                               f"({found.group(1) or found.group(2)}); loading them could run code", path=path,
                               hint="only use run folders written by 'sportscap train'") from None
        detail = re.search(r"WeightsUnpickler error: (.*?)(?: Check the documentation|$)", text)
        raise TrainerError(f"not a readable checkpoint ({type(exc).__name__}: "
                           f"{(detail.group(1) if detail else text)[:200]})", path=path) from None
    if not isinstance(ck, dict) or ck.get("format") != FORMAT:
        raise TrainerError("not a sportscap checkpoint", path=path)
    if int(ck.get("format_version", 0)) > FORMAT_VERSION:
        raise newer_version_error("checkpoint format", ck.get("format_version"), str(FORMAT_VERSION), path=path,
                                  cls=CheckpointVersionError)
    missing = [k for k in REQUIRED if k not in ck]
    if missing:
        raise TrainerError(f"incomplete checkpoint (no {', '.join(missing)})", path=path)
    return ck


def check_identity(ck: dict, path: str | Path, prior: dict | None = None, body_digest: str | None = None) -> None:
    """Raise CheckpointMismatchError when `prior` (a PriorTables.identity) or `body_digest` differ from ck's."""
    have = ck["prior"]
    if prior is not None:
        for key in ("name", "version", "digest", "representation", "mode", "classes"):
            if have.get(key) != prior.get(key):
                raise CheckpointMismatchError(
                    f"checkpoint was trained with prior {have['name']}@{have['version']} "
                    f"(digest {str(have['digest'])[:19]}, {have['mode']}), not {prior['name']}@{prior['version']} "
                    f"(digest {str(prior['digest'])[:19]}, {prior['mode']}): {key} differs",
                    path=path, hint="use the prior it was trained with, or train a new run with another --out")
    if body_digest is not None and ck["body_model"]["digest"] != body_digest:
        raise CheckpointMismatchError(
            f"checkpoint was trained with body model {ck['body_model']['model_id']} "
            f"(digest {ck['body_model']['digest'][:12]}), not this one (digest {body_digest[:12]})",
            path=path, hint="pass the body model it was trained with (--body-model)")
