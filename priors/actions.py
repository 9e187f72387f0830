"""One function per `sportscap priors` command: what the CLI calls (parse there, work here, print there)."""
from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path

from core.errors import NotFoundError, UserInputError
from core.identity import sha256_file
from core.options import given
from priors.artifact import PriorArtifact, check_name, parse_semver, read_artifact, write_artifact
from priors.errors import ArtifactIntegrityError
from priors.bins import BinningConfig, GateConfig
from priors.build import BuildConfig, build_prior
from priors.registry import Record
from priors.remote import open_registry
from priors.representations import get_representation
from priors.space import EmbeddingSpace
from priors.taxonomy import load_taxonomy

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BuildOutcome:
    artifact: PriorArtifact
    path: Path
    status: str           # "published" | "unchanged" | "written"
    binning: dict
    warnings: tuple[str, ...]

    def to_dict(self) -> dict:
        a = self.artifact
        return {"name": a.name, "version": a.version, "path": str(self.path), "status": self.status,
                "digest": a.content_digest, "representation": a.representation,
                "spaces": {m: {"k": s.num_components, "n_frames": s.n_frames,
                               "explained": float(s.eigenvalues.sum() / s.total_variance) if s.total_variance > 0 else None}
                           for m, s in a.spaces.items()},
                "binning": self.binning, "evaluation": a.evaluation, "warnings": list(self.warnings)}


def _body_model(spec: str | None, needed: bool):
    """SMPLArrays for `spec`; the built-in default may be absent when only rotations are built."""
    if spec is None:
        return None, ()
    import body

    try:
        return body.load_body_arrays(spec), ()
    except NotFoundError as exc:
        if spec == "default" and not needed:
            return None, (f"built-in body model not installed ({exc.message}): no mm figures, no body model digest",)
        raise


def build(*, sport: str, name: str, version: str, fits: Path | None = None, store: Path | None = None,
          representation: str | None = None, variance: float | None = None, n_components: int | None = None,
          stride: int | None = None, mirror: bool = False, max_residual_mm: float | None = None,
          max_outlier_frac: float | None = None,
          held_out: tuple[str, ...] | None = None, split_by: str | None = None, default_label: str | None = None,
          taxonomy: str | None = None,
          parent_version: str = "", body_model: str | None = "default", registry: str | Path | None = None,
          out: Path | None = None) -> BuildOutcome:
    """Build from a fits folder (AMASS-style .npz) or the lab store, then publish (or write to `out`).

    representation, variance, split_by, stride, max_residual_mm, max_outlier_frac: None is the library's
    default (`BuildConfig`, `BinningConfig`, `GateConfig`); a space with every component is n_components, not
    variance=None.
    """
    from priors.sources import sequences_from_npz_folder, sequences_from_store

    check_name(name)
    parse_semver(version)  # before the work: a version no file name can hold is refused here
    if representation is None:
        representation = BuildConfig.representation  # the dataclass's default: its one home
    rep = get_representation(representation)
    tax = load_taxonomy(taxonomy or sport)
    reg = open_registry(registry) if out is None else None  # a registry that is a file: refused before the work
    arrays, warnings = _body_model(body_model, needed=not rep.is_rotation)
    if (fits is None) == (store is None):
        raise UserInputError("give exactly one of --fits DIR (AMASS-style .npz fits) or --store DIR")
    if fits is not None:
        seqs = sequences_from_npz_folder(fits, body_model_digest="", body_model_id=arrays.model_id if arrays else "")
    else:
        seqs = sequences_from_store(store, sport)
    gate = dataclasses.replace(GateConfig(), **given(max_residual_mm=max_residual_mm,
                                                      max_outlier_frac=max_outlier_frac))
    config = BuildConfig(name=name, version=version, representation=representation, n_components=n_components,
                         held_out=held_out or None, parent_version=parent_version,
                         binning=BinningConfig(gate, mirror=mirror, default_label=default_label, **given(stride=stride)),
                         **given(variance=variance, split_by=split_by))
    result = build_prior(seqs, tax, config, arrays)
    if arrays is not None and not any(s.body_model_digest for s in seqs):
        warnings += (f"the fits record no body model; recorded {arrays.model_id} (--body-model) as theirs",)
    warnings += tuple(f"space '{m}' not built: {why}" for m, why in result.skipped.items())
    ignored = result.binning.ignored_events
    if ignored:  # e.g. gait events in a jump: say so, a taxonomy rule may be missing (docs/taxonomy-format.md)
        listed = ", ".join(f"{k or '(empty)'} x{n}" for k, n in sorted(ignored.items(), key=lambda kv: -kv[1])[:8])
        warnings += (f"events that open or close no sub-motion of taxonomy {tax.name}@{tax.version} were "
                     f"ignored: {listed}" + (f" and {len(ignored) - 8} more" if len(ignored) > 8 else ""),)
    if out is not None:
        art = write_artifact(result.artifact, out)
        return BuildOutcome(art, Path(out), "written", result.binning.to_dict(), warnings)
    tmp = reg.incoming_path(name, version)
    art = write_artifact(result.artifact, tmp)
    try:
        pub = reg.publish(tmp)
    finally:
        tmp.unlink(missing_ok=True)
    if store is not None:  # the store remembers which fits each published prior came from
        from mocap_ingest.store import Store

        with Store.open(store, create=False) as st:
            st.add_prior_provenance(f"{name}@{version}", [s.fit_id for s in seqs],
                                    {"digest": art.content_digest, "representation": representation})
    return BuildOutcome(art, pub.path, pub.status, result.binning.to_dict(), warnings)


def import_smes(path: Path, *, name: str, version: str, registry: str | Path | None = None) -> tuple[Record, Path, str, str]:
    """Import an SMES v1.0 JSON into the registry -> (record, path, status, assumptions)."""
    from priors.smes import ASSUMPTIONS, read_smes

    art = read_smes(path, name=name, version=version)
    reg = open_registry(registry)
    tmp = reg.incoming_path(name, version)
    write_artifact(art, tmp)
    try:
        pub = reg.publish(tmp)
    finally:
        tmp.unlink(missing_ok=True)
    return pub.record, pub.path, pub.status, ASSUMPTIONS


def export_smes(spec: str, out: Path, *, space: str = "general", registry: str | Path | None = None) -> Path:
    from priors.smes import write_smes

    return write_smes(open_prior(spec, registry).artifact, out, space)


def _is_artifact_path(spec: str | Path) -> bool:
    """Whether `priors.load` reads `spec` as an artifact file (not a registry spec, not SMES JSON)."""
    text = str(spec)
    suffix = Path(text).suffix.lower()
    return suffix != ".json" and ("@" not in text or suffix in (".h5", ".hdf5"))


def open_prior(spec: str | Path, registry: str | Path | None = None) -> EmbeddingSpace:
    """`priors.load(spec)`; an artifact file the user names is first read in a capped worker process
    (`priors.safe_read`), since damaged HDF5 metadata can crash the HDF5 library."""
    import priors
    from priors.safe_read import check_artifact_file

    if _is_artifact_path(spec):
        check_artifact_file(spec)
    return priors.load(spec, registry)


def show(spec: str, registry: str | Path | None = None) -> dict:
    sp = open_prior(spec, registry)
    a = sp.artifact
    rec = None
    if "@" in str(spec) and not str(spec).endswith((".h5", ".json")):
        rec = open_registry(registry).resolve(str(spec)).to_dict()
    return {"name": a.name, "version": a.version, "digest": a.content_digest, "schema_version": a.schema_version,
            "representation": a.representation, "units": a.units, "dim": a.dim, "origin": a.origin,
            "body_model_id": a.body_model_id, "body_model_digest": a.body_model_digest,
            "taxonomy": f"{a.taxonomy_name}@{a.taxonomy_version}" if a.taxonomy_name else "",
            "code_version": a.code_version, "created_utc": a.created_utc, "parent_version": a.parent_version,
            "n_sources": len(a.sources), "notes": a.notes, "record": rec,
            "spaces": {m: {"k": s.num_components, "n_frames": s.n_frames, "eigenvalue_kind": s.eigenvalue_kind,
                           "total_variance": None if s.total_variance != s.total_variance else s.total_variance,
                           "first_eigenvalues": s.eigenvalues[:5].tolist()} for m, s in a.spaces.items()},
            "evaluation": a.evaluation}


def verify(path: Path, registry: str | Path | None = None) -> dict:
    """Recompute the content digest of `path` (raises ArtifactIntegrityError on mismatch); compare its bytes
    with the registry record of the same name@version when there is one (raises ArtifactIntegrityError when
    they differ: a file is the published one only when its sha256 is the published sha256)."""
    from priors.safe_read import check_artifact_file

    reg = open_registry(registry)
    check_artifact_file(path)
    art = read_artifact(path, verify=True)
    out = {"path": str(path), "name": art.name, "version": art.version, "digest": art.content_digest,
           "schema_version": art.schema_version, "digest_ok": True, "registry": None}
    try:
        rec = reg.resolve(f"{art.name}@{art.version}")
    except (NotFoundError, UserInputError):
        return out
    sha = sha256_file(path)
    if sha != rec.sha256:
        same = "the same" if rec.content_digest == art.content_digest else "a different"
        raise ArtifactIntegrityError(
            f"bytes differ from the published {rec.spec} in registry {reg.root} (sha256 {sha[:12]}, published "
            f"{rec.sha256[:12]}); the file has {same} content digest", path=path,
            hint=f"sportscap priors pull {rec.spec} --to DIR gets the published file")
    out["registry"] = {"published_digest": rec.content_digest, "matches": True, "same_bytes": True}
    return out


def diff(a: str, b: str, registry: str | Path | None = None) -> dict:
    from priors.diff import diff_spaces

    return diff_spaces(open_prior(a, registry), open_prior(b, registry))


__all__ = ["BuildOutcome", "build", "import_smes", "export_smes", "open_prior", "show", "verify", "diff"]
