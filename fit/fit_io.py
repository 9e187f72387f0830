"""Fit files: HDF5, `sportscap.fit` version 1 (spec: docs/fit-format.md). Written atomically; readers refuse
other encodings and newer versions with an upgrade hint."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from core.atomic import atomic_path
from core.errors import MissingFileError, SportscapError
from core.errors import FormatVersionError
from core.h5format import H5Format, check_stamp, write_stamp
from fit.result import Fit
from mocap_ingest.trial import Event

__all__ = ["FIT_ENCODING", "FIT_VERSION", "FitFormatError", "FitVersionError", "write_fit", "read_fit"]

FIT_ENCODING = "sportscap.fit"
FIT_VERSION = 1
FIT_FORMAT = H5Format(FIT_ENCODING, FIT_VERSION, "fit file", keys=("encoding", "version"), readable=(1,))
_ARRAYS = ("betas", "poses", "trans", "frame_valid", "marker_residual_mm", "outlier", "marker_anchors",
           "marker_points", "marker_drift_mm", "layout_vertex_ids")


class FitFormatError(SportscapError):
    """A fit file is damaged, not a fit, or from a newer sportscap."""


class FitVersionError(FitFormatError, FormatVersionError):
    """A fit file's format version is not one this sportscap reads."""


def _json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))


def write_fit(path: str | Path, fit: Fit) -> Path:
    """Write `fit` to `path` (atomic: a reader sees the old file or the complete new one)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            write_stamp(f.attrs, FIT_FORMAT)
            for name in ("trial_id", "layout_name", "body_model_id", "body_model_digest", "code_version"):
                f.attrs[name] = getattr(fit, name)
            f.attrs["subject"] = fit.subject if fit.subject is not None else ""
            f.attrs["has_subject"] = fit.subject is not None
            f.attrs["rate_hz"] = float(fit.rate_hz)
            f.attrs["units"] = "metres, radians, Y up; residuals in mm"
            f.attrs["config"] = _json(fit.config)
            f.attrs["summary"] = _json(fit.summary)
            f.attrs["events"] = _json([[e.label, e.context, e.frame, e.time_s] for e in fit.events])
            for name in _ARRAYS:
                arr = np.asarray(getattr(fit, name))
                f.create_dataset(name, data=arr, compression="gzip" if arr.size > 4096 else None)
            f.create_dataset("marker_labels", data=np.array(fit.marker_labels, dtype=h5py.string_dtype()))
    return path


def read_fit(path: str | Path) -> Fit:
    """Read a fit file; FitFormatError naming the file when it is not a readable `sportscap.fit` v1."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError("fit file not found", path=path)
    try:
        f = h5py.File(path, "r")
    except OSError:
        raise FitFormatError("not an HDF5 file (damaged or truncated fit)", path=path) from None
    with f:
        check_stamp(f.attrs, FIT_FORMAT, path=path, format_error=FitFormatError, version_error=FitVersionError)
        try:
            arrays = {name: f[name][()] for name in _ARRAYS}
            labels = tuple(s.decode() if isinstance(s, bytes) else str(s) for s in f["marker_labels"][()])
            events = tuple(Event(str(a), str(b), int(c), float(d)) for a, b, c, d in json.loads(f.attrs["events"]))
            return Fit(
                trial_id=str(f.attrs["trial_id"]),
                subject=str(f.attrs["subject"]) if bool(f.attrs["has_subject"]) else None,
                rate_hz=float(f.attrs["rate_hz"]),
                marker_labels=labels,
                layout_name=str(f.attrs["layout_name"]),
                body_model_id=str(f.attrs["body_model_id"]),
                body_model_digest=str(f.attrs["body_model_digest"]),
                code_version=str(f.attrs["code_version"]),
                events=events,
                config=json.loads(f.attrs["config"]),
                summary=json.loads(f.attrs["summary"]),
                frame_valid=arrays.pop("frame_valid").astype(bool),
                outlier=arrays.pop("outlier").astype(bool),
                **arrays,
            )
        except (KeyError, ValueError, TypeError) as exc:
            raise FitFormatError(f"fit file is incomplete ({exc})", path=path) from None
