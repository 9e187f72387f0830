"""Parsing data sets: many motions as network inputs with their attributes, in one `.npz` ("sportscap.parse-data"
version 1; read with allow_pickle=False).

Arrays: joints (N, 90, 24, 3) float32 canonical (see `parsing.features`), body_poses (N, 90, 23, 3) float32 rad,
label (N,) str, athlete (N,) str, source (N,) str (how the motion was made: "direct" = forward kinematics of the
simulated poses, "fit" = simulate -> C3D -> ingest -> fit), attr_<name> (N,) str for every schema attribute;
format, version, schema (name), schema_version. The prior is applied at training time (alpha = the body poses
projected into the prior's spaces), so one data set serves any SMPL body-pose prior.
"""
from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from core.atomic import atomic_write
from core.errors import newer_version_error
from parsing.errors import MissingFileError, ParseInputError
from parsing.features import FRAMES, Features
from parsing.schema import Schema, load_schema

__all__ = ["ParseData", "DATA_FORMAT", "DATA_VERSION", "write_data", "read_data", "concat"]

DATA_FORMAT = "sportscap.parse-data"
DATA_VERSION = 1


@dataclass(frozen=True, eq=False)
class ParseData:
    schema: Schema
    joints: np.ndarray
    body_poses: np.ndarray
    attrs: dict[str, np.ndarray]      # name -> (N,) str
    label: np.ndarray
    athlete: np.ndarray
    source: np.ndarray

    def __len__(self) -> int:
        return int(self.joints.shape[0])

    @classmethod
    def build(cls, schema: Schema, items: Sequence[tuple[Features, dict, str, str]]) -> "ParseData":
        """From (features, attributes, athlete, source) tuples; every attribute set is checked by the grammar."""
        labels = [schema.encode(a) for _, a, _, _ in items]
        return cls(schema, np.stack([f.joints for f, _, _, _ in items]).astype(np.float32),
                   np.stack([f.body_poses for f, _, _, _ in items]).astype(np.float32),
                   {n: np.array([a[n] for _, a, _, _ in items]) for n in schema.names}, np.array(labels),
                   np.array([x for _, _, x, _ in items]), np.array([s for _, _, _, s in items]))

    def subset(self, mask) -> "ParseData":
        m = np.asarray(mask)
        return ParseData(self.schema, self.joints[m], self.body_poses[m], {k: v[m] for k, v in self.attrs.items()},
                         self.label[m], self.athlete[m], self.source[m])

    def attr_index(self) -> np.ndarray:
        """(N, A) int64 value indices, schema order."""
        return np.stack([np.array([a.values.index(v) for v in self.attrs[a.name]]) for a in self.schema.attributes],
                        axis=1).astype(np.int64)


def concat(parts: Sequence[ParseData]) -> ParseData:
    s = parts[0].schema
    for p in parts[1:]:
        if (p.schema.name, p.schema.version) != (s.name, s.version):
            raise ParseInputError(f"data sets of schema {s.name} {s.version} and {p.schema.name} {p.schema.version} "
                                  "cannot be mixed")
    return ParseData(s, np.concatenate([p.joints for p in parts]), np.concatenate([p.body_poses for p in parts]),
                     {n: np.concatenate([p.attrs[n] for p in parts]) for n in s.names},
                     np.concatenate([p.label for p in parts]), np.concatenate([p.athlete for p in parts]),
                     np.concatenate([p.source for p in parts]))


def write_data(path: str | Path, data: ParseData) -> Path:
    arrays = {"format": np.array(DATA_FORMAT), "version": np.array(DATA_VERSION), "schema": np.array(data.schema.name),
              "schema_version": np.array(data.schema.version), "joints": data.joints, "body_poses": data.body_poses,
              "label": data.label, "athlete": data.athlete, "source": data.source}
    arrays |= {f"attr_{k}": v for k, v in data.attrs.items()}
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    with atomic_write(path, "wb") as fh:
        fh.write(buf.getvalue())
    return Path(path)


def read_data(path: str | Path) -> ParseData:
    """A data set written by `write_data`; ParseInputError naming the file and the problem otherwise."""
    import zipfile

    path = Path(path)
    if not path.is_file():
        raise MissingFileError("parsing data set not found", path=path)
    try:
        with np.load(path, allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ParseInputError(f"not a readable .npz ({' '.join(str(exc).split())})", path=path) from None
    if str(a.get("format", "")) != DATA_FORMAT:
        raise ParseInputError(f"not a parsing data set (format {str(a.get('format', ''))!r}; make one with "
                              "'sportscap parse simulate')", path=path)
    if int(a["version"]) > DATA_VERSION:
        raise newer_version_error("parsing data set", int(a["version"]), str(DATA_VERSION), path=path)
    schema = load_schema(str(a["schema"]))
    if schema.version != str(a["schema_version"]):
        raise ParseInputError(f"made with schema {schema.name} {a['schema_version']}, this sportscap has "
                              f"{schema.version}", path=path)
    try:
        j, bp = a["joints"], a["body_poses"]
        N = len(j)
        if j.shape[1:] != (FRAMES, 24, 3) or bp.shape != (N, FRAMES, 23, 3):
            raise ParseInputError(f"joints {j.shape} / body_poses {bp.shape} are not (N, {FRAMES}, 24|23, 3)", path=path)
        if not (np.isfinite(j).all() and np.isfinite(bp).all()):
            raise ParseInputError("NaN or infinite values in joints or body_poses", path=path)
        attrs = {n: a[f"attr_{n}"].astype(str) for n in schema.names}
        data = ParseData(schema, j.astype(np.float32), bp.astype(np.float32), attrs, a["label"].astype(str),
                         a["athlete"].astype(str), a["source"].astype(str))
    except KeyError as exc:
        raise ParseInputError(f"the data set lacks {exc}", path=path) from None
    for i in range(N):   # every row is a valid combination that spells its label
        row = {n: attrs[n][i] for n in schema.names}
        try:
            ok = schema.encode(row) == data.label[i]
        except Exception as exc:
            raise ParseInputError(f"row {i}: {exc}", path=path) from None
        if not ok:
            raise ParseInputError(f"row {i}: label {str(data.label[i])!r} does not match its attributes", path=path)
    return data
