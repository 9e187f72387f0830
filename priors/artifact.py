"""Prior artifact files: the in-memory `PriorArtifact`, its HDF5 layout, the content digest, schema dispatch.

One file per `name@version`. The layout of each schema version is specified in docs/prior-artifact-format.md;
readers dispatch on the root attribute `schema_version` and refuse versions they do not know.
Schema 2 is written; schemas 1 and 2 are read (1 is upgraded in memory).
"""
from __future__ import annotations

import contextlib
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
from core.h5format import H5Format, check_stamp, write_stamp
from priors.errors import ArtifactFormatError, ArtifactIntegrityError, ArtifactVersionError, PriorError
from priors.pca import prior_weights

FORMAT = "sportscap.prior"
SCHEMA_VERSION = 2
READABLE_SCHEMAS = (1, 2)
# The root stamp and each space group's, in the spelling schema 2 has always written (the content digest
# covers attribute names: a respelling is a schema change).
ARTIFACT_FORMAT = H5Format(FORMAT, SCHEMA_VERSION, "sportscap prior artifact", keys=("format", "schema_version"),
                           readable=READABLE_SCHEMAS, noun="schema")
SPACE_FORMAT = H5Format("sportscap.pca_space", str(SCHEMA_VERSION), "prior space group",
                        keys=("encoding_type", "encoding_version"), readable=(SCHEMA_VERSION,))
# Left out of the content digest: the digest itself, and the creation time (rebuilding the same data on
# another day gives the same digest).
DIGEST_EXCLUDED_ATTRS = ("content_digest", "created_utc")
# Bounds a reader checks before it reads any data: an artifact is tens to hundreds of KB, but a damaged or
# crafted file can declare a huge compressed (or never written) dataset or attribute that would take
# gigabytes to read. D is at most 72 for the built-in representations.
MAX_DIM = 1024
MAX_SPACES = 1024
MAX_DATA_BYTES = 64 << 20   # every numeric dataset together, as float64
MAX_ATTR_BYTES = 1 << 20    # one attribute
MAX_TEXT_BYTES = 64 << 20   # one fixed-length string dataset
MAX_VERSION_CHARS = 64
_SEMVER = re.compile(r"^(0|[1-9]\d*)\.(0|[1-9]\d*)\.(0|[1-9]\d*)(?:-([0-9A-Za-z.-]+))?$")
_NAME = re.compile(r"^[a-z0-9][a-z0-9._-]{0,63}$")


def parse_semver(version: str) -> tuple:
    """'1.2.3' / '1.2.3-rc.1' -> sortable key; a release sorts after its pre-releases.

    At most MAX_VERSION_CHARS: the version is part of file names (`name@version.deprecated.json`, temp files),
    which the file system limits to 255 bytes."""
    if len(str(version)) > MAX_VERSION_CHARS:
        raise UserInputError(f"version '{str(version)[:20]}...' is {len(str(version))} characters long; at most "
                             f"{MAX_VERSION_CHARS} (MAJOR.MINOR.PATCH, e.g. 1.0.0)")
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
    write_stamp(a, ARTIFACT_FORMAT)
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
        write_stamp(g.attrs, SPACE_FORMAT)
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


def require_file(path: str | Path, what: str) -> Path:
    """`path` as a Path when it names an existing file; MissingFileError naming it otherwise (a name too long
    for the file system included: `Path.is_file` raises for that)."""
    path = Path(path)
    try:
        if path.is_file():
            return path
    except OSError as exc:
        raise MissingFileError(f"cannot read the {what} ({exc.strerror or exc})", path=path) from None
    raise MissingFileError(f"is a folder, not a {what}" if path.is_dir() else f"{what} not found", path=path)


@contextlib.contextmanager
def output_file(path: str | Path, what: str):
    """Around writing `what` to the file `path`: a folder there, a name the file system refuses (too long),
    a read-only folder or a full disk are one PriorError naming the path, not a traceback."""
    path = Path(path)
    try:
        if path.is_dir():
            raise UserInputError(f"is a folder; the {what} needs a file name", path=path)
        yield path
    except OSError as exc:
        raise PriorError(f"cannot write the {what} ({exc.strerror or exc})", path=path) from None


def write_artifact(art: PriorArtifact, path: str | Path) -> PriorArtifact:
    """Write `art` (schema 2) atomically to `path`; returns it with `content_digest` set."""
    import h5py

    check_name(art.name)
    parse_semver(art.version)
    with output_file(path, "prior artifact") as path, atomic_path(path) as tmp:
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
        check_stamp(g.attrs, SPACE_FORMAT, path=path, format_error=ArtifactFormatError,
                    version_error=ArtifactVersionError)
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

# Per schema, the datasets of one space group and their declared shapes; "D", "K", "J" are bound from the
# first dataset that shows them (D from the root attribute `dim` in schema 2) and must agree everywhere.
_SPACE_LAYOUT = {
    1: {"mean": ("D",), "basis": ("D", "K"), "variances": ("K",)},
    2: {"mean": ("D",), "components": ("K", "D"), "eigenvalues": ("K",), "prior_weights": ("K",),
        "cumulative_variance_ratio": ("D",), "reference_rotvec": ("J", 3)},
}
_TEXT = "text"  # a scalar string dataset
_PROVENANCE = {"sources": _TEXT, "fitter_config": _TEXT, "build_config": _TEXT, "notes": _TEXT}
# h5py reports damaged files (flipped bytes, truncated metadata, bad filters) with any of these
_H5_ERRORS = (OSError, RuntimeError, KeyError, ValueError, TypeError, IndexError, OverflowError, AttributeError,
              SystemError)


class _CheckedReader:
    """Reads an open artifact into Nodes the way `load_tree` does, but only what the schema allows: hard
    links only, no unknown members, every attribute size and every dataset's declared shape and type checked
    against the schema before its data is read."""

    def __init__(self, path: Path):
        self.path = path
        self.data_bytes = 0

    def fail(self, message: str) -> ArtifactFormatError:
        return ArtifactFormatError(message, path=self.path)

    def attrs(self, obj, where: str) -> dict:
        out = {}
        for key in obj.attrs:
            aid = obj.attrs.get_id(key)
            nbytes = math.prod(aid.shape or ()) * aid.dtype.itemsize
            if nbytes > MAX_ATTR_BYTES:
                raise self.fail(f"attribute '{key}' of {where} declares {aid.shape} x {aid.dtype} "
                                f"({nbytes} bytes, at most {MAX_ATTR_BYTES} allowed)")
            out[key] = obj.attrs[key]
        return out

    def members(self, group, where: str, layout: dict) -> dict:
        import h5py

        out = {}
        for key in group:
            sub = f"{where.rstrip('/')}/{key}"
            link = group.get(key, getlink=True)
            if isinstance(link, h5py.SoftLink):
                raise self.fail(f"{sub} is a soft link (to {link.path}); prior artifacts hold no links")
            if isinstance(link, h5py.ExternalLink):
                raise self.fail(f"{sub} is an external link (to {link.filename}:{link.path}); prior artifacts "
                                "hold no links and never read other files")
            if not isinstance(link, h5py.HardLink):
                raise self.fail(f"damaged HDF5 file: the link {sub} cannot be read" if link is None else
                                f"{sub} is a {type(link).__name__}, not a group or dataset")
            if key not in layout:
                raise self.fail(f"{sub} is not part of the artifact schema (expected "
                                f"{', '.join(sorted(layout)) or 'nothing'} in {where})")
            out[key] = group[key]
        return out

    def group(self, obj, where: str, layout: dict, dims: dict | None = None) -> Node:
        import h5py

        if not isinstance(obj, h5py.Group):
            raise self.fail(f"{where} is a dataset; the schema has a group there")
        attrs = self.attrs(obj, where)
        children = {}
        members = self.members(obj, where, layout)
        if dims is not None:  # a space group: every dataset's declared shape is checked before any is read
            local = dict(dims)  # K is per space; D (and J) are shared by all spaces
            for key in (k for k in layout if k in members):  # layout order binds D, K, J predictably
                self.shape(members[key], f"{where}/{key}", layout[key], local)
            for sym in ("D", "J"):
                if sym in local:
                    dims.setdefault(sym, local[sym])
        for key, child in members.items():
            sub = f"{where.rstrip('/')}/{key}"
            spec = layout[key]
            if spec == _TEXT:
                children[key] = self.text(child, sub)
            else:
                children[key] = self.numeric(child, sub)
        return Node(attrs, children)

    def shape(self, ds, where: str, spec: tuple, dims: dict) -> None:
        import h5py

        if not isinstance(ds, h5py.Dataset):
            raise self.fail(f"{where} is a group; the schema has a dataset there")
        if ds.dtype.kind != "f" or ds.dtype.itemsize > 8:
            raise self.fail(f"{where} has type {ds.dtype}; the schema stores float64")
        shape = tuple(ds.shape) if ds.shape is not None else None
        if shape is None or len(shape) != len(spec):
            raise self.fail(f"{where} declares shape {shape}; the schema expects {_fmt(spec)}")
        for sym, n in zip(spec, shape):
            if isinstance(sym, str) and sym not in dims:
                limit = dims.get("D", MAX_DIM) if sym == "K" else MAX_DIM
                if not 1 <= n <= limit:
                    raise self.fail(f"{where} declares shape {shape}: {sym} = {n} lies outside 1..{limit}")
                dims[sym] = n
                if sym == "D":
                    dims["J"] = n // 3 if n % 3 == 0 else -1
        want = tuple(dims.get(s, s) if isinstance(s, str) else s for s in spec)
        if shape != want:
            raise self.fail(f"{where} declares shape {shape}; the schema expects {_fmt(spec)} = {want}")

    def numeric(self, ds, where: str) -> Node:
        nbytes = math.prod(ds.shape) * 8
        self.data_bytes += nbytes
        if self.data_bytes > MAX_DATA_BYTES:
            raise self.fail(f"the arrays declare more than {MAX_DATA_BYTES >> 20} MiB (at {where})")
        return Node(self.attrs(ds, where), None, ds[()], ds.dtype.kind)

    def text(self, ds, where: str) -> Node:
        import h5py

        if not isinstance(ds, h5py.Dataset):
            raise self.fail(f"{where} is a group; the schema has a string dataset there")
        info = h5py.check_string_dtype(ds.dtype)
        if info is None or ds.shape != ():
            raise self.fail(f"{where} declares {ds.shape} x {ds.dtype}; the schema has one string there")
        if info.length is not None and info.length > MAX_TEXT_BYTES:
            raise self.fail(f"{where} declares a {info.length}-byte string (at most {MAX_TEXT_BYTES})")
        return Node(self.attrs(ds, where), None, ds[()], ds.dtype.kind)

    def root(self, f, schema: int, attrs: dict) -> Node:
        keys = _space_keys(attrs, self)
        space = _SPACE_LAYOUT[schema]
        dims: dict = {}
        if schema >= 2:
            try:
                D = int(attrs["dim"])
            except (KeyError, TypeError, ValueError):
                raise self.fail("prior artifact lacks an integer root attribute dim")
            if not 1 <= D <= MAX_DIM:
                raise self.fail(f"root attribute dim = {D} lies outside 1..{MAX_DIM}")
            dims = {"D": D, "J": D // 3 if D % 3 == 0 else -1}
            layout = {"provenance": _PROVENANCE, "evaluation": _TEXT, "spaces": {k: space for k in keys}}
        else:
            layout = {k: space for k in keys}
        members = self.members(f, "/", layout)
        children = {}
        for key, child in members.items():
            spec = layout[key]
            if key == "spaces" and schema >= 2:
                children[key] = self.spaces(child, "/spaces", spec, dims)
            elif spec == _TEXT:
                children[key] = self.text(child, f"/{key}")
            elif schema == 1:
                children[key] = self.group(child, f"/{key}", spec, dims)
            else:
                children[key] = self.group(child, f"/{key}", spec)
        return Node(attrs, children)

    def spaces(self, obj, where: str, layout: dict, dims: dict) -> Node:
        import h5py

        if not isinstance(obj, h5py.Group):
            raise self.fail(f"{where} is a dataset; the schema has a group there")
        members = self.members(obj, where, layout)
        children = {k: self.group(v, f"{where}/{k}", layout[k], dims) for k, v in members.items()}
        return Node(self.attrs(obj, where), children)


def _fmt(spec: tuple) -> str:
    return "(" + ", ".join(str(s) for s in spec) + ("," if len(spec) == 1 else "") + ")"


def _space_keys(attrs: dict, reader: _CheckedReader) -> list[str]:
    try:
        keys = json.loads(_str(attrs["spaces"]))
    except KeyError:
        raise reader.fail("prior artifact lacks the root attribute spaces")
    except (ValueError, RecursionError, UnicodeDecodeError):
        raise reader.fail("root attribute spaces is not a JSON list")
    if (not isinstance(keys, list) or not all(isinstance(k, str) and k and "/" not in k for k in keys)
            or len(set(keys)) != len(keys) or not 1 <= len(keys) <= MAX_SPACES):
        raise reader.fail(f"root attribute spaces must list 1..{MAX_SPACES} distinct space names")
    return keys


def read_artifact(path: str | Path, *, verify: bool = True) -> PriorArtifact:
    """Read a prior artifact of any known schema; with `verify` the content digest is recomputed and checked.

    The file's structure is checked against its schema before any data is read (see `_CheckedReader`); a
    damaged or hostile file is an ArtifactFormatError, never a traceback.
    """
    import h5py

    path = require_file(path, "prior artifact")
    try:
        f = h5py.File(path, "r")
    except _H5_ERRORS as exc:
        raise ArtifactFormatError(f"not an HDF5 file ({_one_line(exc)})", path=path)
    reader = _CheckedReader(path)
    try:
        with f:
            attrs = reader.attrs(f, "/")
            schema = check_stamp(attrs, ARTIFACT_FORMAT, path=path, format_error=ArtifactFormatError,
                                 version_error=ArtifactVersionError)
            read = _READERS[schema]
            tree = reader.root(f, schema, attrs)  # one read of everything; the digest and the reader use it
    except _H5_ERRORS as exc:
        raise ArtifactFormatError(f"damaged HDF5 file ({_one_line(exc)})", path=path)
    if verify:
        stored = _str(tree.attrs.get("content_digest", ""))
        try:
            actual = compute_digest(tree)
        except (TypeError, ValueError, UnicodeDecodeError, RecursionError) as exc:  # attributes no JSON can hold
            raise ArtifactFormatError(f"damaged prior artifact: {_one_line(exc)}", path=path)
        if stored != actual:
            raise ArtifactIntegrityError(f"content digest mismatch: stored {stored[:19]}..., computed "
                                         f"{actual[:19]}...; the file was modified after it was written",
                                         path=path, hint="pull it again from the registry")
    try:
        return read(tree, path)
    except (KeyError, ValueError, TypeError, RecursionError, AttributeError) as exc:
        raise ArtifactFormatError(f"damaged prior artifact (schema {schema}): {_one_line(exc)}", path=path)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:300] or type(exc).__name__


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
    "output_file",
    "require_file",
    "parse_semver",
    "check_name",
]
