"""Marker layouts: each canonical marker label -> (vertex of the body model, distance from the skin).

A layout belongs to one body-model topology, recorded by `model_id` and `model_digest` (SMPLArrays.digest).
The default model's layouts ship as JSON in body/data/layouts/; for any other SMPL-like model they are
derived with the same anatomical rules (body/markers/rules.py). Labels are canonical (see labels.py):
CMU's LFWT/LBWT/RBAC are stored as LASI/LPSI/RBAK.

File format (JSON, "format": "sportscap-marker-layout", "version": 1): name, model_id, model_digest,
default_offset_m, rules_doc, and per marker, in order: labels [M], vertex_ids [M], offsets_m [M] (metres) and
rules {label: rule text}.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Iterable

import numpy as np

from body.arrays import SMPLArrays
from body.markers.labels import canonical_label, is_unlabeled
from body.markers.rules import MARKER_SETS, place_markers, rules_for
from body.markers import rules as _rules_module
from core.atomic import atomic_write_text
from core.errors import MissingFileError, SportscapError, UserInputError
from core.errors import FormatVersionError, newer_version_error, unknown_version_error

__all__ = [
    "DEFAULT_OFFSET_M", "LAYOUT_DIR", "LayoutFormatError", "LayoutMismatchError", "LayoutVersionError", "MarkerLayout",
    "available_layouts", "best_layout_for", "check_marker_set", "derive_layout", "known_labels", "load_layout",
    "resolve_layout", "save_layout", "write_derived_layout",
]

FORMAT = "sportscap-marker-layout"
VERSION = 1
DEFAULT_OFFSET_M = 0.0095  # 14 mm markers: 7 mm radius + ~2.5 mm base and tape
LAYOUT_DIR = Path(__file__).resolve().parents[1] / "data" / "layouts"
DEFAULT_MODEL_ID = "default-anny-smpl24"


class LayoutFormatError(SportscapError):
    """A marker-layout file is damaged, of an unknown version or inconsistent."""


class LayoutVersionError(LayoutFormatError, FormatVersionError):
    """A marker-layout file of a version this sportscap does not read (usually: a newer one)."""


class LayoutMismatchError(SportscapError):
    """A marker layout was made for another body model than the one it is used with."""


@dataclass(frozen=True, eq=False)
class MarkerLayout:
    """Where each marker of a set sits on one body model. M markers. The one layout type: the fitter, the
    simulator and the layout files all use it.

    labels:       M canonical labels (unique).
    vertex_ids:   (M,) int64 vertex index on the model's topology.
    offsets_m:    (M,) float64 metres: marker centre to skin, along the vertex normal.
    rules:        M anatomical rules (text) that chose each vertex.
    model_id, model_digest: the body model the vertex ids refer to (SMPLArrays.model_id / .digest).
    """

    name: str
    labels: tuple[str, ...]
    vertex_ids: np.ndarray
    offsets_m: np.ndarray
    rules: tuple[str, ...]
    model_id: str
    model_digest: str

    def __post_init__(self) -> None:  # one dtype whatever the caller passed: the digest and the fit files rely on it
        object.__setattr__(self, "labels", tuple(self.labels))
        object.__setattr__(self, "vertex_ids", np.asarray(self.vertex_ids, dtype=np.int64))
        object.__setattr__(self, "offsets_m", np.asarray(self.offsets_m, dtype=np.float64))

    @property
    def digest(self) -> str:
        """16 hex digits naming what a fit depends on: labels, vertex ids, offsets to 1e-6 m (not name or rules).

        Stored fits' calibration keys and config hashes include it: changing the formula re-fits every store."""
        h = hashlib.sha256("\n".join(self.labels).encode())
        h.update(self.vertex_ids.tobytes())
        h.update(np.round(self.offsets_m, 6).tobytes())
        return h.hexdigest()[:16]

    def __len__(self) -> int:
        return len(self.labels)

    def index(self, label: str) -> int:
        """Position of a (raw or canonical) label in this layout; NotFound -> UserInputError."""
        canon = canonical_label(label)
        try:
            return self.labels.index(canon)
        except ValueError:
            raise UserInputError(f"marker '{label}' is not in layout '{self.name}'") from None

    def place(self, vertices, normals):
        """Marker centres (..., M, 3) = vertices[..., ids, :] + offsets * normals[..., ids, :].

        vertices, normals: (..., V, 3) numpy arrays or torch tensors (unit normals), metres.
        """
        ids = self.vertex_ids
        offs = self.offsets_m
        if not isinstance(vertices, np.ndarray):  # torch: index and scale on its own device/dtype
            import torch

            ids_t = torch.as_tensor(ids, device=vertices.device)
            offs_t = torch.as_tensor(offs, device=vertices.device, dtype=vertices.dtype)
            return vertices[..., ids_t, :] + offs_t[:, None] * normals[..., ids_t, :]
        return vertices[..., ids, :] + offs[:, None] * normals[..., ids, :]

    def check_model(self, arrays: SMPLArrays, source: str | Path | None = None, model_ref: str | None = None) -> None:
        """Raise LayoutMismatchError unless this layout was made for `arrays` (same digest).

        model_ref: how the user named the model (the --body-model value), for the command in the hint.
        """
        if self.model_digest != arrays.digest:
            raise LayoutMismatchError(
                f"layout '{self.name}' was made for body model '{self.model_id}' (digest {self.model_digest[:12]}), "
                f"not for '{arrays.model_id}' (digest {arrays.digest[:12]}): its vertex ids would be other points "
                f"of this body", path=source, hint=_hint_for(self.name, model_ref))


def available_layouts() -> tuple[str, ...]:
    """Names of the standard marker sets (each ships for the default model and derives for others)."""
    return tuple(MARKER_SETS)


@lru_cache(maxsize=1)
def known_labels() -> frozenset[str]:
    """Every canonical label of every standard layout (the ingest reader reports the others)."""
    return frozenset(label for labels in MARKER_SETS.values() for label in labels)


def best_layout_for(labels: Iterable[str]) -> tuple[str, tuple[str, ...], tuple[str, ...]]:
    """The standard layout that covers most of `labels` (raw C3D labels; prefixes and aliases resolved).

    Returns (layout name, matched canonical labels, unmatched canonical labels), both in input order without
    duplicates; unlabeled points ('*12') are ignored. Ties go to the layout with fewer markers left unused.
    """
    seen: list[str] = []
    for raw in labels:
        if is_unlabeled(raw):
            continue
        canon = canonical_label(raw)
        if canon and canon not in seen:
            seen.append(canon)
    best = None
    for name, layout_labels in MARKER_SETS.items():
        have = set(layout_labels)
        matched = tuple(c for c in seen if c in have)
        key = (len(matched), -(len(have) - len(matched)))
        if best is None or key > best[0]:
            best = (key, name, matched, tuple(c for c in seen if c not in have))
    return best[1], best[2], best[3]  # type: ignore[index]  (MARKER_SETS is never empty)


def derive_layout(arrays: SMPLArrays, marker_set: str = "plug-in-gait-39",
                  offset_m: float = DEFAULT_OFFSET_M) -> MarkerLayout:
    """Place `marker_set` on `arrays` with the anatomical rules (rest mesh, beta = 0, T-pose).

    offset_m: marker centre to skin for every marker whose rule does not set its own (the wrist bar's).
    """
    if not (math.isfinite(offset_m) and 0.0 < offset_m < 0.05):
        raise UserInputError(f"marker offset {offset_m} m is out of range (0, 0.05)")
    rules = rules_for(marker_set)
    ids = place_markers(arrays, rules)
    return MarkerLayout(
        name=marker_set,
        labels=tuple(r.label for r in rules),
        vertex_ids=ids,
        offsets_m=np.array([float(offset_m) if r.skin_offset_m is None else r.skin_offset_m for r in rules]),
        rules=tuple(r.describe() for r in rules),
        model_id=arrays.model_id,
        model_digest=arrays.digest,
    )


def _to_json(layout: MarkerLayout) -> str:
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "name": layout.name,
        "model_id": layout.model_id,
        "model_digest": layout.model_digest,
        "default_offset_m": DEFAULT_OFFSET_M,
        "rules_doc": " ".join((_rules_module.__doc__ or "").split()),
        "labels": list(layout.labels),
        "vertex_ids": [int(v) for v in layout.vertex_ids],
        "offsets_m": [float(o) for o in layout.offsets_m],
        "rules": {lab: rule for lab, rule in zip(layout.labels, layout.rules)},
    }
    return json.dumps(doc, indent=1) + "\n"


def save_layout(layout: MarkerLayout, path: str | Path) -> Path:
    """Write `layout` as JSON, atomically. Returns the path."""
    return atomic_write_text(Path(path), _to_json(layout))


def _read(path: Path) -> MarkerLayout:
    if not path.is_file():
        raise MissingFileError("marker layout file not found", path=path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise LayoutFormatError(f"not a readable JSON marker layout ({exc.__class__.__name__})", path=path) from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise LayoutFormatError(f"not a marker layout (expected \"format\": \"{FORMAT}\")", path=path,
                                hint="write one with 'sportscap body layout --body-model MODEL --out FILE' or "
                                     "body.markers.save_layout")
    version = doc.get("version")
    if isinstance(version, int) and version > VERSION:
        raise newer_version_error("marker-layout", version, str(VERSION), path=path, cls=LayoutVersionError)
    if version != VERSION:
        raise unknown_version_error("marker-layout", repr(version), str(VERSION), path=path, cls=LayoutVersionError)
    try:
        labels = tuple(str(x) for x in doc["labels"])
        ids = np.array([int(x) for x in doc["vertex_ids"]], dtype=np.int64)
        offs = np.array([float(x) for x in doc["offsets_m"]], dtype=np.float64)
        rules_doc = doc.get("rules", {})
        rules = tuple(str(rules_doc.get(lab, "")) for lab in labels)
        if not (len(labels) == ids.shape[0] == offs.shape[0]):
            raise ValueError(f"{len(labels)} labels, {ids.shape[0]} vertex ids, {offs.shape[0]} offsets")
        layout = MarkerLayout(name=str(doc["name"]), labels=labels, vertex_ids=ids, offsets_m=offs, rules=rules,
                              model_id=str(doc["model_id"]), model_digest=str(doc["model_digest"]))
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise LayoutFormatError(f"incomplete marker layout ({exc.__class__.__name__}: {exc})", path=path) from None
    if len(set(labels)) != len(labels) or not labels:
        raise LayoutFormatError("marker labels are empty or repeated", path=path)
    if np.any(ids < 0) or not np.all(np.isfinite(offs)) or np.any(offs < 0):
        raise LayoutFormatError("negative vertex id or invalid offset", path=path)
    return layout


def _hint_for(layout_name: str, model_ref: str | None) -> str:
    """The fix for a layout made for another model: a standard set derived on the model in use."""
    model = model_ref or "MODEL"
    if layout_name in MARKER_SETS:
        return (f"derive it for this model: sportscap body layout --body-model {model} --marker-set {layout_name} "
                f"--out FILE, or pass --layout {layout_name}")
    return (f"use a layout made for this model, or derive a standard set on it: sportscap body layout --body-model "
            f"{model} --marker-set {'|'.join(MARKER_SETS)} --out FILE")


def _standard(name: str, arrays: SMPLArrays | None) -> MarkerLayout:
    """A standard set: the shipped file for the default model (or no model), derived by the rules otherwise."""
    if arrays is not None and arrays.model_id != DEFAULT_MODEL_ID:
        return derive_layout(arrays, name)
    shipped = LAYOUT_DIR / f"{name}.json"
    if not shipped.is_file():
        if arrays is not None:
            return derive_layout(arrays, name)
        raise MissingFileError(f"the shipped layout '{name}' is not installed", path=shipped,
                               hint="run 'make default-body-model'")
    layout = _read(shipped)
    if arrays is None or layout.model_digest == arrays.digest:
        return layout
    return derive_layout(arrays, name)


def _layout_path(name_or_path: str | Path, base_dir: str | Path | None) -> Path:
    """The file a non-standard layout reference names (relative ones against `base_dir`), or UserInputError
    when it is neither a standard name nor an existing file."""
    path = Path(name_or_path).expanduser()
    if base_dir is not None and not path.is_absolute():
        path = Path(base_dir) / path
    if not path.exists() and isinstance(name_or_path, str) and path.suffix == "":
        raise UserInputError(f"unknown marker layout '{name_or_path}'",
                             hint="use one of " + ", ".join(MARKER_SETS)
                                  + ", or a layout file written by 'sportscap body layout ... --out FILE'")
    return path


def resolve_layout(layout: MarkerLayout | str | Path | None, arrays: SMPLArrays, *,
                   labels: Iterable[str] | None = None, base_dir: str | Path | None = None,
                   model_ref: str | None = None) -> MarkerLayout:
    """The layout to place markers on `arrays`: every user of vertex ids (the fitter, the simulator) comes here.

    A standard name ("plug-in-gait-39", "cmu-41") gives the shipped layout on the default model and one
    derived by the rules on any other. A file (relative paths against `base_dir` when given) must be a
    sportscap-marker-layout of a known version made for `arrays` (same digest) whose vertex ids exist on it:
    LayoutFormatError / LayoutMismatchError otherwise, naming the command that writes the right one. A
    MarkerLayout object is checked the same way; None is the standard layout that best matches `labels`
    (raw trial labels). model_ref: how the user named the model (the --body-model value), for that command.
    """
    path = None
    if layout is None:
        if labels is None:
            raise TypeError("resolve_layout(None, ...) needs the trial's labels to pick the best match")
        layout = best_layout_for(labels)[0]
    if isinstance(layout, str) and layout in MARKER_SETS:
        return _standard(layout, arrays)
    if not isinstance(layout, MarkerLayout):
        path = _layout_path(layout, base_dir)
        layout = _read(path)
    layout.check_model(arrays, path, model_ref)
    if len(layout) and layout.vertex_ids.max() >= arrays.num_vertices:
        raise LayoutFormatError(f"vertex id {int(layout.vertex_ids.max())} is outside the model's "
                                f"{arrays.num_vertices} vertices", path=path)
    return layout


def load_layout(name_or_path: str | Path, arrays: SMPLArrays | None = None) -> MarkerLayout:
    """A marker layout by standard name ("plug-in-gait-39", "cmu-41") or file path.

    With `arrays` this is `resolve_layout` (the model is always checked). Without, it is for the labels
    only (a file's format and version are checked, not its model): never place markers with it.
    """
    if arrays is not None:
        return resolve_layout(name_or_path, arrays)
    if isinstance(name_or_path, str) and name_or_path in MARKER_SETS:
        return _standard(name_or_path, None)
    return _read(_layout_path(name_or_path, None))


def check_marker_set(value: str, base_dir: str | Path | None = None) -> Path | None:
    """What a session's `marker_set` may be: a standard name (returns None) or an existing layout file of a
    known format and version (returns its path; relative ones against `base_dir`, the session folder).

    The body model is chosen at fit time, so the file's model is checked there (resolve_layout).
    """
    if value in MARKER_SETS:
        return None
    if not value.strip():
        raise UserInputError("the marker set is empty")
    path = Path(value).expanduser()
    if base_dir is not None and not path.is_absolute():
        path = Path(base_dir) / path
    if not path.is_file():
        raise UserInputError("neither a known marker set nor an existing layout file"
                             + (f" (no file {path})" if path.suffix else ""),
                             hint="one of: " + ", ".join(MARKER_SETS) + "; or a layout file relative to the session "
                                  "folder, written with 'sportscap body layout ... --out FILE'")
    _read(path)
    return path


def write_derived_layout(body_model: str | Path, marker_set: str, out: str | Path,
                         offset_m: float = DEFAULT_OFFSET_M) -> MarkerLayout:
    """Load `body_model` ("default" or an SMPL .pkl/.npz path), derive `marker_set` on it, write it to `out`."""
    from body.loaders import load_body_arrays  # the loaders import torch-free numpy only, but keep it lazy

    if marker_set not in MARKER_SETS:
        raise UserInputError(f"unknown marker set '{marker_set}'", hint="choose one of: " + ", ".join(MARKER_SETS))
    layout = derive_layout(load_body_arrays(body_model), marker_set, offset_m)
    save_layout(layout, out)
    return layout
