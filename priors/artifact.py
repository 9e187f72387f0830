"""Prior artifact files: the in-memory `PriorArtifact`, its HDF5 layout, the content digest, schema dispatch.

One file per `name@version`. The layout of each schema version is specified in docs/prior-artifact-format.md;
readers dispatch on the root attribute `schema_version` and refuse versions they do not know.
Schema 2 is written; schemas 1 and 2 are read (1 is upgraded in memory).
"""
from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from core.atomic import atomic_path
from core.errors import MissingFileError, UserInputError
from priors.errors import ArtifactFormatError, ArtifactIntegrityError, ArtifactVersionError
from priors.pca import prior_weights

FORMAT = "sportscap.prior"
SCHEMA_VERSION = 2
READABLE_SCHEMAS = (1, 2)
# Left out of the content digest: the digest itself, and the creation time (rebuilding the same data on
# another day gives the same digest).
DIGEST_EXCLUDED_ATTRS = ("content_digest", "created_utc")
_SEMVER = re.compile(r"^(0|[1-9]\d*)\.(0|[1-9]\d*)\.(0|[1-9]\d*)(?:-([0-9A-Za-z.-]+))?$")
_NAME = re.compile(r"^[a-z0-9][a-z0-9._-]{0,63}$")


def parse_semver(version: str) -> tuple:
    """'1.2.3' / '1.2.3-rc.1' -> sortable key; a release sorts after its pre-releases."""
    m = _SEMVER.match(str(version))
    if not m:
        raise UserInputError(f"version '{version}' is not semantic (MAJOR.MINOR.PATCH, e.g. 1.0.0)")
    major, minor, patch, pre = m.groups()
    return (int(major), int(minor), int(patch), pre is None, pre or "")


def check_name(name: str) -> str:
    if not _NAME.match(str(name)):
        raise UserInputError(f"prior name '{name}' must be lower case letters, digits, '.', '_' or '-' "
                             "(at most 64, starting with a letter or digit)")
    return name


@dataclass(frozen=True, eq=False)
class Subspace:
    """One PCA embedding space (a sub-motion's or the general one). D dims, K components.

    mean (D,), components (K, D) orthonormal rows, eigenvalues (K,) (variances, i.e. scatter / (n - 1), or
    unnormalized scatter when `eigenvalue_kind == "scatter"`), weights (K,) L_prior weights, cumulative_ratio
    (D,) cumulative share of the total variance (NaN where unknown), reference (J, 3) continuity anchor for
    rotation representations or None. total_variance: trace of the covariance (NaN unknown); n_frames (-1 unknown).
    """

    name: str
    mean: np.ndarray
    components: np.ndarray
    eigenvalues: np.ndarray
    weights: np.ndarray
    eigenvalue_kind: str = "variance"
    total_variance: float = math.nan
    n_frames: int = -1
    cumulative_ratio: np.ndarray | None = None
    reference: np.ndarray | None = None
    variance_threshold: float = math.nan

    @property
    def dim(self) -> int:
        return int(self.mean.shape[0])

    @property
    def num_components(self) -> int:
        return int(self.components.shape[0])


@dataclass(frozen=True, eq=False)
class PriorArtifact:
    """Everything one artifact file holds. spaces: name -> Subspace (sub-motions in taxonomy order, then
    "general"). sources: one dict per trial (session_id, trial_id, fit_id, content_hash, athlete, frames)."""

    name: str
    version: str
    representation: str
    units: str
    spaces: dict[str, Subspace]
    body_model_id: str = ""
    body_model_digest: str = ""
    joint_names: tuple[str, ...] = ()
    taxonomy_name: str = ""
    taxonomy_version: str = ""
    sources: tuple[dict, ...] = ()
    fitter_config: dict = field(default_factory=dict)
    build_config: dict = field(default_factory=dict)
    evaluation: dict = field(default_factory=dict)
    notes: str = ""
    origin: str = "build"
    code_version: str = ""
    created_utc: str = ""
    parent_version: str = ""
    schema_version: int = SCHEMA_VERSION
    content_digest: str = ""

    @property
    def dim(self) -> int:
        return next(iter(self.spaces.values())).dim


# ------------------------------------------------------------------------------------------------- digest

def _canon_value(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray):
        return [_canon_value(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return value.item()
    return value


class Node:
    """An HDF5 group or dataset read into memory once: `attrs` (dict), children by name, data at `node[()]`."""

    __slots__ = ("attrs", "children", "data", "is_group", "kind")

    def __init__(self, attrs: dict, children: dict | None = None, data: Any = None, kind: str = ""):
        self.attrs = attrs
        self.children = children or {}
        self.data = data
        self.is_group = children is not None
        self.kind = kind  # dataset dtype kind

    def __getitem__(self, key):
        return self.data if key == () else self.children[key]

    def __contains__(self, key) -> bool:
        return key in self.children

    def __iter__(self):
        return iter(self.children)


def load_tree(obj) -> Node:
    """Read an open h5py File/Group (recursively) into Nodes: every attribute and dataset once."""
    import h5py

    attrs = {k: obj.attrs[k] for k in obj.attrs}
    if isinstance(obj, h5py.Group):
        return Node(attrs, {k: load_tree(obj[k]) for k in obj})
    return Node(attrs, None, obj[()], obj.dtype.kind)


def compute_digest(tree) -> str:
    """sha256 over every group, dataset (path, dtype, shape, C-order bytes) and attribute (name, JSON value)
    except DIGEST_EXCLUDED_ATTRS, visited in sorted path order: the same data gives the same digest.
    `tree`: a Node (see `load_tree`) or an open h5py file."""
    if not isinstance(tree, Node):
        tree = load_tree(tree)
    h = hashlib.sha256()

    def attrs(node: Node, path: str) -> None:
        for key in sorted(node.attrs):
            if path == "/" and key in DIGEST_EXCLUDED_ATTRS:
                continue
            h.update(f"A {path} {key} ".encode())
            h.update(json.dumps(_canon_value(node.attrs[key]), sort_keys=True).encode())

    def visit(node: Node, path: str) -> None:
        attrs(node, path)
        for key in sorted(node.children):
            item = node.children[key]
            sub = f"{path.rstrip('/')}/{key}"
            if item.is_group:
                h.update(f"G {sub} ".encode())
                visit(item, sub)
            else:
                data = item.data
                if isinstance(data, (bytes, str)) or item.kind in "OSU":
                    h.update(f"S {sub} ".encode() + json.dumps(_canon_value(data)).encode())
                else:
                    arr = np.ascontiguousarray(data, dtype=np.float64 if item.kind == "f" else np.int64)
                    h.update(f"D {sub} {arr.dtype.str} {arr.shape} ".encode())
                    h.update(arr.tobytes())
                attrs(item, sub)

    visit(tree, "/")
    return "sha256:" + h.hexdigest()


# ------------------------------------------------------------------------------------------------- writing

def _dataset(group, name: str, data: np.ndarray, units: str, axes: str) -> None:
    ds = group.create_dataset(name, data=np.ascontiguousarray(data, dtype=np.float64), track_times=False)
    ds.attrs["units"] = units
    ds.attrs["shape"] = axes


def _text(group, name: str, value: Any) -> None:
    import h5py

    text = value if isinstance(value, str) else json.dumps(value, sort_keys=True, default=_canon_value)
    group.create_dataset(name, data=text, dtype=h5py.string_dtype("utf-8"), track_times=False)


def _write_into(f, art: PriorArtifact) -> str:
    """Write `art` (schema 2) into the open h5py file `f`; returns the content digest (also stored)."""
    a = f.attrs
    a["format"] = FORMAT
    a["schema_version"] = SCHEMA_VERSION
    a["name"] = art.name
    a["version"] = art.version
    a["representation"] = art.representation
    a["dim"] = art.dim
    a["units"] = art.units
    a["body_model_id"] = art.body_model_id
    a["body_model_digest"] = art.body_model_digest
    a["joint_names"] = json.dumps(list(art.joint_names))
    a["taxonomy_name"] = art.taxonomy_name
    a["taxonomy_version"] = art.taxonomy_version
    a["spaces"] = json.dumps(list(art.spaces))
    a["origin"] = art.origin
    a["code_version"] = art.code_version
    a["created_utc"] = art.created_utc
    a["parent_version"] = art.parent_version
    prov = f.create_group("provenance")
    _text(prov, "sources", list(art.sources))
    _text(prov, "fitter_config", art.fitter_config)
    _text(prov, "build_config", art.build_config)
    _text(prov, "notes", art.notes)
    _text(f, "evaluation", art.evaluation)
    spaces = f.create_group("spaces")
    u = art.units
    for key, sp in art.spaces.items():
        g = spaces.create_group(key)
        g.attrs["encoding_type"] = "sportscap.pca_space"
        g.attrs["encoding_version"] = str(SCHEMA_VERSION)
        g.attrs["n_components"] = sp.num_components
        g.attrs["n_frames"] = int(sp.n_frames)
        g.attrs["total_variance"] = float(sp.total_variance)
        g.attrs["eigenvalue_kind"] = sp.eigenvalue_kind
        g.attrs["variance_threshold"] = float(sp.variance_threshold)
        _dataset(g, "mean", sp.mean, u, "(D,)")
        _dataset(g, "components", sp.components, "1 (orthonormal rows)", "(K, D)")
        ev_units = f"({u})^2" + (" x frames (unnormalized scatter)" if sp.eigenvalue_kind == "scatter" else "")
        _dataset(g, "eigenvalues", sp.eigenvalues, ev_units, "(K,)")
        _dataset(g, "prior_weights", sp.weights, f"1/({u}), normalized to mean 1", "(K,)")
        if sp.cumulative_ratio is not None:
            _dataset(g, "cumulative_variance_ratio", sp.cumulative_ratio, "1", "(D,)")
        if sp.reference is not None:
            _dataset(g, "reference_rotvec", sp.reference, "rad", "(J, 3)")
    digest = compute_digest(f)
    a["content_digest"] = digest
    return digest


def write_artifact(art: PriorArtifact, path: str | Path) -> PriorArtifact:
    """Write `art` (schema 2) atomically to `path`; returns it with `content_digest` set."""
    import h5py

    check_name(art.name)
    parse_semver(art.version)
    with atomic_path(Path(path)) as tmp:
        with h5py.File(tmp, "w") as f:
            digest = _write_into(f, art)
    return replace(art, content_digest=digest, schema_version=SCHEMA_VERSION)


def artifact_digest(art: PriorArtifact) -> str:
    """The content digest `art` would get when written (computed on an in-memory HDF5 file)."""
    import h5py
    import uuid

    with h5py.File(f"mem-{uuid.uuid4().hex}.h5", "w", driver="core", backing_store=False) as f:
        return _write_into(f, art)


# ------------------------------------------------------------------------------------------------- reading

def _str(v: Any) -> str:
    return v.decode("utf-8") if isinstance(v, bytes) else str(v)


def _json_text(group, name: str, default: Any) -> Any:
    if name not in group:
        return default
    return json.loads(_str(group[name][()]))


def _read_v2(f, path: Path) -> PriorArtifact:
    a = f.attrs
    spaces = {}
    for key in json.loads(_str(a["spaces"])):
        g = f["spaces"][key]
        spaces[key] = Subspace(
            name=key, mean=g["mean"][()], components=g["components"][()], eigenvalues=g["eigenvalues"][()],
            weights=g["prior_weights"][()], eigenvalue_kind=_str(g.attrs["eigenvalue_kind"]),
            total_variance=float(g.attrs["total_variance"]), n_frames=int(g.attrs["n_frames"]),
            cumulative_ratio=g["cumulative_variance_ratio"][()] if "cumulative_variance_ratio" in g else None,
            reference=g["reference_rotvec"][()] if "reference_rotvec" in g else None,
            variance_threshold=float(g.attrs["variance_threshold"]))
    prov = f["provenance"]
    return PriorArtifact(
        name=_str(a["name"]), version=_str(a["version"]), representation=_str(a["representation"]),
        units=_str(a["units"]), spaces=spaces, body_model_id=_str(a["body_model_id"]),
        body_model_digest=_str(a["body_model_digest"]), joint_names=tuple(json.loads(_str(a["joint_names"]))),
        taxonomy_name=_str(a["taxonomy_name"]), taxonomy_version=_str(a["taxonomy_version"]),
        sources=tuple(_json_text(prov, "sources", [])), fitter_config=_json_text(prov, "fitter_config", {}),
        build_config=_json_text(prov, "build_config", {}), evaluation=_json_text(f, "evaluation", {}),
        notes=_str(prov["notes"][()]) if "notes" in prov else "", origin=_str(a["origin"]),
        code_version=_str(a["code_version"]), created_utc=_str(a["created_utc"]),
        parent_version=_str(a["parent_version"]), schema_version=2, content_digest=_str(a["content_digest"]))


def _read_v1(f, path: Path) -> PriorArtifact:
    """Schema 1 (sportscap 0.0.x): one group per space at the root holding mean (D,), basis (D, K) and
    variances (K,); taxonomy as 'name@version'; no weights, totals, frame counts or references."""
    a = f.attrs
    spaces = {}
    for key in json.loads(_str(a["spaces"])):
        g = f[key]
        var = g["variances"][()]
        spaces[key] = Subspace(name=key, mean=g["mean"][()], components=np.ascontiguousarray(g["basis"][()].T),
                               eigenvalues=var, weights=prior_weights(var))
    tax_name, _, tax_version = _str(a.get("taxonomy", "")).partition("@")
    rep = _str(a["representation"])
    return PriorArtifact(
        name=_str(a["name"]), version=_str(a["version"]), representation=rep,
        units="rad" if rep.startswith("smpl") else "m", spaces=spaces, body_model_id=_str(a["body_model_id"]),
        body_model_digest=_str(a["body_model_digest"]), taxonomy_name=tax_name, taxonomy_version=tax_version,
        notes="read from schema 1: prior weights recomputed from the variances; total variance and frame counts "
              "unknown", schema_version=1, content_digest=_str(a["content_digest"]))


_READERS = {1: _read_v1, 2: _read_v2}


def read_artifact(path: str | Path, *, verify: bool = True) -> PriorArtifact:
    """Read a prior artifact of any known schema; with `verify` the content digest is recomputed and checked."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise MissingFileError("prior artifact not found", path=path)
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise ArtifactFormatError(f"not an HDF5 file ({exc})", path=path)
    with f:
        if _str(f.attrs.get("format", "")) != FORMAT:
            raise ArtifactFormatError(f"not a sportscap prior artifact (root attribute format != '{FORMAT}')",
                                      path=path)
        try:
            schema = int(f.attrs["schema_version"])
        except (KeyError, TypeError, ValueError):
            raise ArtifactFormatError("prior artifact lacks an integer schema_version", path=path)
        reader = _READERS.get(schema)
        if reader is None:
            raise ArtifactVersionError(
                f"prior artifact schema version {schema} is unknown to sportscap "
                f"(this one reads {', '.join(map(str, READABLE_SCHEMAS))})", path=path,
                hint="upgrade sportscap (pip install -U sportscap) to read it")
        tree = load_tree(f)  # one read of everything; the digest and the reader both use it
    if verify:
        stored = _str(tree.attrs.get("content_digest", ""))
        actual = compute_digest(tree)
        if stored != actual:
            raise ArtifactIntegrityError(f"content digest mismatch: stored {stored[:19]}..., computed "
                                         f"{actual[:19]}...; the file was modified after it was written",
                                         path=path, hint="pull it again from the registry")
    try:
        return reader(tree, path)
    except (KeyError, ValueError, TypeError) as exc:
        raise ArtifactFormatError(f"damaged prior artifact (schema {schema}): {exc}", path=path)


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


__all__ = [
    "FORMAT",
    "SCHEMA_VERSION",
    "READABLE_SCHEMAS",
    "Subspace",
    "PriorArtifact",
    "compute_digest",
    "load_tree",
    "Node",
    "write_artifact",
    "artifact_digest",
    "read_artifact",
    "file_sha256",
    "parse_semver",
    "check_name",
]
