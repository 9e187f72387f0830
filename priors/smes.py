"""Interop with SportsCap's released Sports Motion Embedding Spaces (SMES v1.0 JSON).

SMES v1.0: {"mean": [D], "basis": [D][K] (orthonormal columns), "eigenv": [K]}, written by Python's
`json.dump(..., indent=4)`; one file per sport, no version, units or provenance.

What import assumes (recorded in the artifact's notes):
- the file holds one space for the whole sport: it becomes the space "general" (no sub-motion spaces);
- `eigenv` are eigenvalues of the unnormalized scatter matrix and the frame count N is unknown, so they are
  stored exactly as given with `eigenvalue_kind = "scatter"`; variances (scatter / (N - 1)), the total
  variance and n_frames are recorded as unknown (NaN / -1), and `sample()` refuses such a space;
- prior weights W = lambda^-1/2 / mean(lambda^-1/2) do not depend on the scale of lambda, so scatter gives
  the same W the variances would: they are exact despite the unknown N;
- D = 69 is SMPL body pose (joints 1..23, radians, SMPL order) -> representation smpl_body; D = 50 is taken
  as 25 OpenPose BODY_25 joints x 2D, normalization undocumented -> representation "smes_2d_body25";
- the body model is the official SMPL, digest unknown: `check_compatible` cannot check it and warns;
- rotvecs are used as stored: no continuity reference (SMES does not say how it handled angles near pi).
Export writes the same three keys in the same layout, so import -> export reproduces the file byte for byte.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from core.atomic import atomic_write_text
from core.errors import MissingFileError
from core.identity import sha256_file
from core.timestamps import utc_now
from core.version import __version__
from priors.artifact import PriorArtifact, Subspace, check_name, output_file, parse_semver
from priors.errors import ArtifactFormatError, PriorError
from priors.pca import prior_weights
from priors.representations import REPRESENTATIONS
from priors.taxonomy import GENERAL

SMES_2D = "smes_2d_body25"
ASSUMPTIONS = (
    "Imported from SMES v1.0 JSON. eigenvalues are the file's 'eigenv' as given: unnormalized scatter "
    "(frame count unknown), eigenvalue_kind='scatter'; variances, total variance and n_frames unknown; "
    "prior weights W = eigenv^-1/2 normalized to mean 1 (scale-free, so exact without the frame count); "
    "one space 'general' for the whole sport; body model: official SMPL, digest unknown; no continuity "
    "reference.")


def _smes_representation(D: int, path: Path) -> tuple[str, str, tuple[str, ...]]:
    if D == 69:
        rep = REPRESENTATIONS["smpl_body"]
        return rep.name, rep.units, rep.joint_names
    if D == 50:
        return SMES_2D, "normalized (SMES, undocumented)", tuple(f"body25_{i}" for i in range(25))
    raise ArtifactFormatError(f"SMES mean has {D} values; known layouts are 69 (SMPL body pose) and 50 "
                              "(25 2D joints)", path=path)


# The released files are 23-64 KB (D = 69, K = 25); even K = D = 69 is ~130 KB. Anything much larger is not
# SMES and is refused before parsing (a 1e9-element list would otherwise take gigabytes to reject).
MAX_SMES_BYTES = 4 << 20


def _read_text(path: Path) -> str:
    """The file's text, refused before parsing when it is larger than MAX_SMES_BYTES (read bounded, so a
    device or a file that grows while read cannot exhaust memory either)."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_SMES_BYTES + 1)
    except FileNotFoundError:
        raise MissingFileError("SMES file not found", path=path)
    except IsADirectoryError:
        raise ArtifactFormatError("is a folder, not an SMES JSON file", path=path)
    except OSError as exc:
        raise MissingFileError(f"cannot read the SMES file ({exc.strerror or exc})", path=path)
    if len(raw) > MAX_SMES_BYTES:
        raise ArtifactFormatError(f"file is larger than {MAX_SMES_BYTES >> 20} MiB; SMES v1.0 files are under "
                                  "1 MiB (D = 69 or 50 values per vector)", path=path)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ArtifactFormatError(f"not valid SMES JSON: not UTF-8 text ({exc.reason} at byte {exc.start})",
                                  path=path)


def _refuse_constant(name: str):
    raise ValueError(f"{name} is not a number SMES can hold")


def _numbers(value, key: str, depth: int, path: Path) -> np.ndarray:
    """A JSON list (depth 1) or list of equal-length lists (depth 2) of finite numbers -> float64 array.

    Checked element by element: numpy would turn null into NaN, true into 1.0 and "1.5" into 1.5 silently.
    """
    rows = value if depth == 2 else [value]
    if not isinstance(value, list) or (depth == 2 and not all(isinstance(r, list) for r in rows)):
        want = "a list of numbers" if depth == 1 else "a list of lists of numbers"
        raise ArtifactFormatError(f"SMES '{key}' must be {want}", path=path)
    for i, row in enumerate(rows):
        bad = next((j for j, x in enumerate(row) if type(x) not in (int, float)), None)
        if bad is not None:
            where = f"[{i}][{bad}]" if depth == 2 else f"[{bad}]"
            raise ArtifactFormatError(f"SMES '{key}'{where} is {json.dumps(row[bad])[:40]}, not a number",
                                      path=path)
    if depth == 2 and len({len(r) for r in rows}) > 1:
        raise ArtifactFormatError(f"SMES '{key}' rows have different lengths "
                                  f"({', '.join(map(str, sorted({len(r) for r in rows})))})", path=path)
    try:
        arr = np.asarray(value, dtype=np.float64)
    except OverflowError:  # an integer beyond float64
        raise ArtifactFormatError(f"SMES '{key}' holds an integer too large for a float", path=path)
    if depth == 2 and arr.ndim == 1:  # [] -> (0,): no rows at all
        arr = arr.reshape(0, 0)
    if not np.all(np.isfinite(arr)):
        idx = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise ArtifactFormatError(f"SMES '{key}'{list(idx)} is {arr[idx]} (numbers must be finite; 1e400 "
                                  "overflows to inf)", path=path)
    return arr


def read_smes(path: str | Path, *, name: str | None = None, version: str = "1.0.0") -> PriorArtifact:
    """An SMES v1.0 JSON file -> PriorArtifact (not yet written); see the module docstring for assumptions.

    Refused (ArtifactFormatError, one line): files over MAX_SMES_BYTES, invalid or too deeply nested JSON,
    NaN/Infinity/null/non-numbers, values that overflow to inf, inconsistent shapes, K = 0 or K > D, negative
    or all-zero eigenvalues, a basis whose columns are not orthonormal.
    """
    path = Path(path)
    text = _read_text(path)
    try:
        data = json.loads(text, parse_constant=_refuse_constant)
    except RecursionError:
        raise ArtifactFormatError("not valid SMES JSON: nested too deeply", path=path)
    except ValueError as exc:  # JSONDecodeError, and NaN / Infinity refused by _refuse_constant
        raise ArtifactFormatError(f"not valid SMES JSON: {exc}", path=path)
    if not isinstance(data, dict) or not {"mean", "basis", "eigenv"} <= set(data):
        raise ArtifactFormatError("SMES v1.0 JSON needs the keys mean, basis and eigenv", path=path)
    mean = _numbers(data["mean"], "mean", 1, path)
    basis = _numbers(data["basis"], "basis", 2, path)
    eig = _numbers(data["eigenv"], "eigenv", 1, path)
    D = mean.shape[0]
    if basis.shape[0] != D or eig.shape != (basis.shape[1],):
        raise ArtifactFormatError(f"SMES shapes mean {mean.shape}, basis {basis.shape}, eigenv {eig.shape} do not "
                                  "agree (expected (D,), (D, K), (K,))", path=path)
    K = eig.shape[0]
    if not 1 <= K <= D:
        raise ArtifactFormatError(f"SMES space has K = {K} components for D = {D}; it needs 1 <= K <= D", path=path)
    if eig.min() < 0:
        raise ArtifactFormatError(f"SMES eigenv[{int(eig.argmin())}] = {eig.min():g} is negative (eigenvalues of a "
                                  "scatter matrix are >= 0)", path=path)
    if not eig.max() > 0:
        raise ArtifactFormatError("SMES eigenv are all zero: the space has no variance", path=path)
    gram_err = float(np.abs(basis.T @ basis - np.eye(K)).max())
    if not gram_err <= 1e-6:  # written so that NaN fails too
        raise ArtifactFormatError(f"SMES basis columns are not orthonormal (max |B^T B - I| = {gram_err:.2e})",
                                  path=path)
    rep, units, joints = _smes_representation(D, path)
    space = Subspace(name=GENERAL, mean=mean, components=np.ascontiguousarray(basis.T), eigenvalues=eig,
                     weights=prior_weights(eig), eigenvalue_kind="scatter")
    name = check_name(name or path.stem.lower().replace("_", "-"))
    parse_semver(version)
    return PriorArtifact(
        name=name, version=version, representation=rep, units=units, spaces={GENERAL: space},
        body_model_id="smpl" if rep.startswith("smpl") else "", joint_names=joints,
        sources=({"file": path.name, "sha256": sha256_file(path), "format": "SMES v1.0"},),
        notes=ASSUMPTIONS, origin="smes-import", code_version=__version__,
        created_utc=utc_now(), build_config={"smes_max_gram_error": gram_err})


def smes_text(art: PriorArtifact, space: str = GENERAL) -> str:
    """SMES v1.0 JSON text of one space. Variance eigenvalues are turned back into scatter, x (n_frames - 1)."""
    try:
        sp = art.spaces[space]
    except KeyError:
        raise PriorError(f"prior {art.name}@{art.version} has no space '{space}' (has {', '.join(art.spaces)})")
    eig = sp.eigenvalues
    if sp.eigenvalue_kind != "scatter":
        if sp.n_frames < 2:
            raise PriorError(f"space '{space}' has variances but no frame count, so its SMES scatter is unknown")
        eig = eig * (sp.n_frames - 1)
    data = {"mean": sp.mean.tolist(), "basis": sp.components.T.tolist(), "eigenv": eig.tolist()}
    return json.dumps(data, indent=4)


def write_smes(art: PriorArtifact, out: str | Path, space: str = GENERAL) -> Path:
    """Write one space of `art` as SMES v1.0 JSON (atomically)."""
    text = smes_text(art, space)
    with output_file(out, "SMES JSON") as out:
        return atomic_write_text(out, text)


__all__ = ["ASSUMPTIONS", "MAX_SMES_BYTES", "SMES_2D", "read_smes", "smes_text", "write_smes"]
