"""Paired image/pose datasets on disk: the `sportscap-pairs` HDF5 format (v1.0), writer and reader.

One file `pairs.h5` per dataset folder (spec: docs/run-folder-format.md). Root attributes:
`encoding_type = "sportscap-pairs"`, `encoding_version = "1.0"`, `joint_format = "BODY_25"`,
`submotions` (JSON list), `source`, `meta` (JSON). Datasets, N frames:

- images      (N, H, W, 3) uint8 RGB: the person-centred crop the network sees.
- joints2d    (N, 25, 2) float32, pixels of the crop (x right, y down, pixel centres at i + 0.5).
- visibility  (N, 25) uint8: 0 not labeled, 1 labeled but not visible, 2 visible (COCO / SMART).
- bbox        (N, 4) float32 [x0, y0, width, height] of the crop in the source frame, pixels.
- submotion   (N,) int16 index into `submotions`, -1 unknown.
- optional: poses (N, 72) float32 SMPL axis-angle with the root in the camera frame (radians);
  betas (N, S) float32; joints3d (N, 24, 3) float32 metres, camera frame (x right, y up, z toward camera);
  split (N,) uint8, 0 train, 1 held out.
Writers may add datasets and root attributes of their own (the capture export does, `pairs.export`);
readers ignore what they do not know. This module is the format's one writer, reader and validation.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from core.atomic import atomic_path
from core.errors import MissingFileError, UserInputError
from core.h5format import H5Format, check_stamp, major_version, write_stamp
from pairs.errors import DatasetFormatError, DatasetVersionError

__all__ = ["ENCODING_TYPE", "ENCODING_VERSION", "PairedData", "read_pairs", "write_pairs", "dataset_file"]

ENCODING_TYPE = "sportscap-pairs"
ENCODING_VERSION = "1.0"
# minor versions add optional entries: every 1.x reads
PAIRS_FORMAT = H5Format(ENCODING_TYPE, ENCODING_VERSION, "sportscap-pairs dataset",
                        keys=("encoding_type", "encoding_version"), readable=(1,), parse=major_version)
FILENAME = "pairs.h5"
_OPTIONAL = ("poses", "betas", "joints3d", "split")
_DATASETS = {"images", "joints2d", "visibility", "bbox", "submotion", *_OPTIONAL}
_ATTRS = {"encoding_type", "encoding_version", "joint_format", "submotions", "source", "meta"}


@dataclass
class PairedData:
    """A dataset in memory (arrays as documented in the module docstring)."""

    images: np.ndarray
    joints2d: np.ndarray
    visibility: np.ndarray
    bbox: np.ndarray
    submotion: np.ndarray
    submotions: tuple[str, ...]
    poses: np.ndarray | None = None
    betas: np.ndarray | None = None
    joints3d: np.ndarray | None = None
    split: np.ndarray | None = None
    source: str = "unknown"
    meta: dict = field(default_factory=dict)
    path: Path | None = None

    def __len__(self) -> int:
        return int(self.images.shape[0])

    @property
    def image_size(self) -> tuple[int, int]:
        return int(self.images.shape[1]), int(self.images.shape[2])

    def held_out(self, fraction: float = 0.1, seed: int = 0) -> np.ndarray:
        """(N,) bool, True for held-out frames: the stored split if any, else a fixed random `fraction`."""
        if self.split is not None:
            return np.asarray(self.split) == 1
        n = len(self)
        rng = np.random.default_rng(seed)
        out = np.zeros(n, bool)
        out[rng.permutation(n)[: max(1, int(round(fraction * n))) if n > 1 else 0]] = True
        return out

    def validate(self) -> "PairedData":
        where = self.path or "<dataset>"
        n = len(self)
        if self.images.ndim != 4 or self.images.shape[-1] != 3 or self.images.dtype != np.uint8:
            raise DatasetFormatError(f"images must be (N, H, W, 3) uint8, got {self.images.shape} {self.images.dtype}",
                                     path=where)
        shapes = {"joints2d": (n, 25, 2), "visibility": (n, 25), "bbox": (n, 4), "submotion": (n,)}
        for name, shape in shapes.items():
            if tuple(getattr(self, name).shape) != shape:
                raise DatasetFormatError(f"{name} has shape {tuple(getattr(self, name).shape)}, expected {shape}",
                                         path=where)
        for name, tail in (("poses", (72,)), ("joints3d", (24, 3))):
            a = getattr(self, name)
            if a is not None and tuple(a.shape) != (n, *tail):
                raise DatasetFormatError(f"{name} has shape {tuple(a.shape)}, expected {(n, *tail)}", path=where)
        if self.betas is not None and (self.betas.ndim != 2 or self.betas.shape[0] != n):
            raise DatasetFormatError(f"betas has shape {tuple(self.betas.shape)}, expected ({n}, S)", path=where)
        sm = np.asarray(self.submotion)
        if n and (sm.min() < -1 or sm.max() >= len(self.submotions)):
            raise DatasetFormatError(f"submotion indices must lie in -1..{len(self.submotions) - 1}", path=where)
        return self


def dataset_file(path: str | Path) -> Path:
    """The pairs.h5 of a dataset folder (or the file itself)."""
    p = Path(path)
    return p / FILENAME if p.is_dir() or p.suffix != ".h5" else p


def refuse_existing_pairs(path: str | Path) -> None:
    """Raise UserInputError when `path` already holds a paired dataset (runs trained on it record its digest)."""
    target = dataset_file(path)
    if target.exists():
        raise UserInputError("a paired dataset already exists here", path=target,
                             hint="choose another --out, or pass --overwrite to replace it; a run trained on it "
                                  "cannot resume after that")


def write_pairs(path: str | Path, data: PairedData, *, extras: Mapping[str, np.ndarray] | None = None,
                attrs: Mapping[str, str] | None = None, overwrite: bool = False) -> Path:
    """Write `data` atomically as DATASET/pairs.h5 (a folder path) or to the .h5 path given; an existing
    dataset is only replaced with `overwrite` (else UserInputError, the old file untouched).

    The one writer of the format (train-synth and the capture export both use it). `extras`: further
    datasets, written as given after the core ones (readers ignore what they do not know); `attrs`: further
    root attributes, written after `meta`. Neither may reuse a name of the format.
    """
    data.validate()
    extras, attrs = dict(extras or {}), dict(attrs or {})
    clash = sorted((set(extras) & _DATASETS) | (set(attrs) & _ATTRS))
    if clash:
        raise ValueError(f"extras/attrs may not replace the format's own entries: {clash}")
    ragged = sorted(k for k, a in extras.items() if np.shape(a)[:1] != (len(data),))
    if ragged:
        raise ValueError(f"extras must hold one row per frame ({len(data)}): {ragged}")
    target = dataset_file(path)
    if not overwrite:
        refuse_existing_pairs(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        _write_pairs_file(target, data, extras, attrs, overwrite)
    except FileExistsError:  # another writer finished first
        refuse_existing_pairs(target)
        raise
    return target


def _stamp(f, data: PairedData) -> None:
    """The root attributes that say what the file is (the one place they are written)."""
    write_stamp(f.attrs, PAIRS_FORMAT)
    f.attrs["joint_format"] = "BODY_25"
    f.attrs["submotions"] = json.dumps(list(data.submotions))
    f.attrs["source"] = data.source
    f.attrs["meta"] = json.dumps(data.meta, sort_keys=True)


def _write_pairs_file(target: Path, data: PairedData, extras: dict, attrs: dict, overwrite: bool) -> None:
    import h5py

    with atomic_path(target, overwrite=overwrite) as tmp, h5py.File(tmp, "w") as f:
        _stamp(f, data)
        for name, value in attrs.items():
            f.attrs[name] = value
        h, w = data.image_size
        f.create_dataset("images", data=data.images, chunks=(min(len(data), 64), h, w, 3), compression="lzf")
        f.create_dataset("joints2d", data=data.joints2d.astype(np.float32))
        f.create_dataset("visibility", data=data.visibility.astype(np.uint8))
        f.create_dataset("bbox", data=data.bbox.astype(np.float32))
        f.create_dataset("submotion", data=data.submotion.astype(np.int16))
        for name in _OPTIONAL:
            a = getattr(data, name)
            if a is not None:
                f.create_dataset(name, data=a.astype(np.uint8 if name == "split" else np.float32))
        for name, a in extras.items():
            f.create_dataset(name, data=a)


def read_pairs(path: str | Path) -> PairedData:
    """Read a dataset folder (or its pairs.h5) fully into memory; refuses unknown formats and versions."""
    import h5py

    target = dataset_file(path)
    if not target.exists():
        raise MissingFileError("no paired dataset here (expected pairs.h5)", path=target,
                               hint="make one with 'sportscap train-synth' or 'sportscap capture export-pairs'")
    try:
        f = h5py.File(target, "r")
    except OSError as exc:
        raise DatasetFormatError(f"not a readable HDF5 file ({exc})", path=target) from None
    with f:
        check_stamp(f.attrs, PAIRS_FORMAT, path=target, format_error=DatasetFormatError,
                    version_error=DatasetVersionError)
        if str(f.attrs.get("joint_format", "")) != "BODY_25":
            raise DatasetFormatError(f"joint_format must be BODY_25, got {f.attrs.get('joint_format')!r}", path=target)
        try:
            arrays = {k: f[k][()] for k in ("images", "joints2d", "visibility", "bbox", "submotion")}
            opt = {k: (f[k][()] if k in f else None) for k in _OPTIONAL}
            subs = tuple(json.loads(f.attrs["submotions"]))
            meta = json.loads(f.attrs.get("meta", "{}"))
            source = str(f.attrs.get("source", "unknown"))
        except (KeyError, ValueError) as exc:
            raise DatasetFormatError(f"missing or damaged entry ({exc})", path=target) from None
    return PairedData(submotions=subs, source=source, meta=meta, path=target,
                      **arrays, **opt).validate()
