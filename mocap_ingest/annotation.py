"""Sub-motion annotations of a trial: labelled frame intervals, or one label for the whole trial.

The one parser of annotation files (spec: docs/taxonomy-format.md, "Labels of a trial"):
- CSV: a header with start|start_frame, end|end_frame and label|submotion columns; one interval per row;
- JSON: a list of {"start", "end", "label"} objects (or start_frame/end_frame), {"intervals": [...]}, or
  {"label": "twist"} for the whole trial;
- TOML (`<stem>.submotions.toml`, which `session init` attaches): the JSON object shapes, `[[intervals]]`
  tables with start, end, label, or `label = "twist"`.
Frames are inclusive, 0 = the first stored frame; overlapping intervals are an error. Ingest parses the
file, so a bad one is refused naming the user's file and line, and the store keeps `Annotation.to_json()`;
later stages read that. Frame ranges are checked where the frame count is known (priors/bins.py).
"""
from __future__ import annotations

import csv
import io
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.errors import MissingFileError
from mocap_ingest.errors import AnnotationError
from mocap_ingest.trial import display_text

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["Annotation", "Interval", "load_annotation", "parse_annotation"]

FORMS = (".csv", ".json", ".toml")


@dataclass(frozen=True)
class Interval:
    """A labeled frame range of one trial: frames start..end, both inclusive, 0 = first stored frame."""

    start: int
    end: int
    label: str


@dataclass(frozen=True)
class Annotation:
    """A parsed annotation file: `intervals` (sorted by start, never overlapping) or, for a whole-trial
    label, `intervals` None and `label` set. source: the file as the user named it."""

    intervals: tuple[Interval, ...] | None
    label: str | None
    source: str = ""

    def spans(self, num_frames: int) -> list[tuple[int, int, str]]:
        """(start, end inclusive, label) per interval; a whole-trial label spans frames 0..num_frames-1."""
        if self.intervals is not None:
            return [(iv.start, iv.end, iv.label) for iv in self.intervals]
        return [(0, num_frames - 1, self.label)] if self.label is not None else []

    def to_json(self) -> dict[str, Any]:
        ivs = None if self.intervals is None else [[iv.start, iv.end, iv.label] for iv in self.intervals]
        return {"source": self.source, "intervals": ivs, "label": self.label}

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> Annotation:
        ivs = doc.get("intervals")
        return cls(None if ivs is None else tuple(Interval(int(s), int(e), str(lab)) for s, e, lab in ivs),
                   doc.get("label"), str(doc.get("source", "")))


def load_annotation(path: str | Path, *, name: str | None = None) -> Annotation:
    """Read and check an annotation file (see the module docstring). name: the file name that says the form
    (CSV, JSON or TOML by its suffix) when `path` has none, e.g. a store object; without one, text starting
    with '[' or '{' is JSON, else CSV. Raises AnnotationError / MissingFileError naming `path`."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except (FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        what = "annotation file not found" if isinstance(exc, FileNotFoundError) else "annotation file cannot be read"
        raise MissingFileError(what, path=path) from None
    return parse_annotation(data, path, name=name)


def parse_annotation(data: bytes, path: str | Path, *, name: str | None = None) -> Annotation:
    """The annotation in `data`, the bytes of the file `path` (named in errors); `name` as in `load_annotation`."""
    path = Path(path)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise AnnotationError(f"not UTF-8 text (byte {exc.start})", path=path) from None
    kind = Path(name).suffix.lower() if name is not None else path.suffix.lower()
    if kind not in FORMS:  # e.g. a content-addressed store object: decide by the content
        kind = ".json" if text.lstrip()[:1] in ("[", "{") else ".csv"
    source = display_text(str(name if name is not None else path))
    if kind == ".csv":
        rows = _csv_rows(text, path)
    else:
        try:
            doc = json.loads(text) if kind == ".json" else tomllib.loads(text)
        except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
            raise AnnotationError(f"not valid {kind[1:].upper()}: {exc}", path=path) from None
        if isinstance(doc, dict) and "label" in doc and "intervals" not in doc:
            return Annotation(None, str(doc["label"]), source)
        rows = _document_rows(doc, path)
    ivs = sorted(((_interval(s, e, lab, path, where), where) for s, e, lab, where in rows), key=lambda x: x[0].start)
    for (a, wa), (b, wb) in zip(ivs, ivs[1:]):
        if b.start <= a.end:
            raise AnnotationError(f"intervals {a.start}..{a.end} ({a.label}, {wa}) and {b.start}..{b.end} "
                                  f"({b.label}, {wb}) overlap", path=path)
    return Annotation(tuple(iv for iv, _ in ivs), None, source)


def _csv_rows(text: str, path: Path) -> list[tuple[Any, Any, Any, str]]:
    reader = csv.DictReader(io.StringIO(text))
    try:
        cols = {(c or "").strip().lower(): c for c in (reader.fieldnames or [])}
        need = {"start": ("start", "start_frame"), "end": ("end", "end_frame"), "label": ("label", "submotion")}
        found = {}
        for key, names in need.items():
            col = next((cols[n] for n in names if n in cols), None)
            if col is None:
                raise AnnotationError(f"CSV header lacks a '{key}' column (has {sorted(cols)})", path=path)
            found[key] = col
        # reader.line_num: the file's line of the row just read (blank lines are skipped, not counted out)
        return [(row[found["start"]], row[found["end"]], row[found["label"]], f"line {reader.line_num}")
                for row in reader]
    except csv.Error as exc:
        raise AnnotationError(f"line {reader.line_num}: not valid CSV: {exc}", path=path) from None


def _document_rows(doc: Any, path: Path) -> list[tuple[Any, Any, Any, str]]:
    items = doc.get("intervals") if isinstance(doc, dict) else doc
    if not isinstance(items, list):
        raise AnnotationError("expected a list of intervals or {'intervals': [...]} or {'label': ...}", path=path)
    rows = []
    for i, it in enumerate(items):
        if not isinstance(it, dict):
            raise AnnotationError(f"interval {i} is not an object", path=path)
        rows.append((it.get("start", it.get("start_frame")), it.get("end", it.get("end_frame")), it.get("label"),
                     f"interval {i}"))
    return rows


def _interval(start, end, label, path: Path, where: str) -> Interval:
    try:
        s, e = int(start), int(end)
    except (TypeError, ValueError):
        raise AnnotationError(f"{where}: start and end must be integer frames, got {start!r}, {end!r}",
                              path=path) from None
    if not label or not str(label).strip():
        raise AnnotationError(f"{where}: empty label", path=path)
    if s < 0 or e < s:
        raise AnnotationError(f"{where}: interval {s}..{e} is empty or negative", path=path)
    return Interval(s, e, str(label).strip())
