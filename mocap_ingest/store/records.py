"""What the store hands out: frozen records of sessions, trials, fits and ingest outcomes."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from mocap_ingest.annotation import Annotation, load_annotation
from mocap_ingest.errors import AnnotationError

__all__ = ["SessionRecord", "TrialRecord", "FitRecord", "IngestResult", "VerifyReport"]


@dataclass(frozen=True)
class SessionRecord:
    session_id: str
    date: str | None
    athlete: str | None
    sex: str | None
    sport: str | None
    marker_set: str | None
    up_axis: str | None
    trials: int                      # trials in the catalog
    manifest: dict[str, Any] | None  # the session.toml contents, None for ad-hoc sessions

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class TrialRecord:
    """One trial revision (the latest unless asked otherwise). Paths are absolute."""

    trial_id: str
    session_id: str
    name: str
    revision: int
    sha256: str
    source: str                      # path the file was ingested from
    subject: str | None
    kind: str                        # static | motion
    frames: int
    rate_hz: float
    markers: int
    missing: float                   # share of missing marker samples
    athlete: str | None
    sport: str | None
    sex: str | None
    marker_set: str | None
    array_path: str
    raw_path: str
    annotation_path: str | None
    ingested_at: str
    summary: dict[str, Any] = field(default_factory=dict)
    annotation_name: str | None = None  # the annotation file's name when it was stored

    @property
    def rate(self) -> float:
        return self.rate_hz

    @property
    def annotation(self) -> Annotation | None:
        """The trial's sub-motion annotation as parsed at ingest (`summary["annotation"]`), None without one.
        Revisions stored before ingest parsed annotations hold only the raw object: it is parsed here."""
        if "annotation" in self.summary:
            return Annotation.from_json(self.summary["annotation"])
        if self.annotation_path is None:
            return None
        try:
            return load_annotation(self.annotation_path, name=self.annotation_name)
        except AnnotationError as exc:
            raise AnnotationError(exc.message, path=exc.path, hint=(
                f"stored by an older sportscap from {self.annotation_name or 'an annotation file'} of trial "
                f"{self.trial_id}, unchecked: fix that file and ingest the trial again")) from None

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class FitRecord:
    fit_id: str
    trial_id: str
    revision: int
    session_id: str
    config_hash: str
    config: dict[str, Any]
    summary: dict[str, Any]
    body_model_digest: str
    path: str
    sha256: str
    created_at: str

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class IngestResult:
    """Outcome of ingesting one file. status: ingested | new revision | unchanged | failed."""

    path: str
    status: str
    sha256: str | None = None
    trials: tuple[TrialRecord, ...] = ()
    error: str | None = None
    warnings: tuple[str, ...] = ()
    details: tuple[dict[str, Any], ...] = ()   # per trial: frames, rate, matched, missing, unknown, events

    @property
    def ok(self) -> bool:
        return self.status != "failed"

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["trials"] = [t.trial_id for t in self.trials]
        return d


@dataclass(frozen=True)
class VerifyReport:
    ok: bool
    problems: tuple[str, ...]        # inconsistencies: missing or damaged files the catalog points to
    orphans: tuple[str, ...]         # files no catalog row refers to (left by an interrupted write; harmless)
    checked: int                     # files checked

    def to_json(self) -> dict[str, Any]:
        return asdict(self)
