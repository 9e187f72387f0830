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
from core.version import __version__
from priors.artifact import PriorArtifact, Subspace, check_name, file_sha256, parse_semver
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


def read_smes(path: str | Path, *, name: str | None = None, version: str = "1.0.0") -> PriorArtifact:
    """An SMES v1.0 JSON file -> PriorArtifact (not yet written); see the module docstring for assumptions."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise MissingFileError("SMES file not found", path=path)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ArtifactFormatError(f"not valid SMES JSON: {exc}", path=path)
    if not isinstance(data, dict) or not {"mean", "basis", "eigenv"} <= set(data):
        raise ArtifactFormatError("SMES v1.0 JSON needs the keys mean, basis and eigenv", path=path)
    try:
        mean = np.asarray(data["mean"], dtype=np.float64)
        basis = np.asarray(data["basis"], dtype=np.float64)
        eig = np.asarray(data["eigenv"], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ArtifactFormatError(f"SMES arrays are not numeric: {exc}", path=path)
    D = mean.shape[0] if mean.ndim == 1 else -1
    if mean.ndim != 1 or basis.ndim != 2 or basis.shape[0] != D or eig.shape != (basis.shape[1],):
        raise ArtifactFormatError(f"SMES shapes mean {mean.shape}, basis {basis.shape}, eigenv {eig.shape} do not "
                                  "agree (expected (D,), (D, K), (K,))", path=path)
    gram_err = float(np.abs(basis.T @ basis - np.eye(basis.shape[1])).max())
    if gram_err > 1e-6:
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
        sources=({"file": path.name, "sha256": file_sha256(path), "format": "SMES v1.0"},),
        notes=ASSUMPTIONS, origin="smes-import", code_version=__version__,
        created_utc=_now(), build_config={"smes_max_gram_error": gram_err})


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
    return atomic_write_text(out, smes_text(art, space))


def _now() -> str:
    import datetime as _dt

    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z")


__all__ = ["ASSUMPTIONS", "SMES_2D", "read_smes", "smes_text", "write_smes"]
