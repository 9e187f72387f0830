"""Session manifests (`session.toml`): who was captured, doing what, with which markers, in which files.

A session folder holds the C3D files of one capture session and one `session.toml` (format spec in
docs/store-format.md). Paths inside it are relative to the folder. Example:

    format = "sportscap.session"
    version = 1

    [session]
    id = "2026-12-13-diving-A01"
    date = "2026-12-13"
    athlete = "A01"              # pseudonymous id, never a name
    sex = "female"               # female | male | neutral: picks the body model
    sport = "diving"
    marker_set = "plug-in-gait-39"  # the fitter's layout: a standard set or a layout file (relative path)
    up_axis = "+Z"               # optional: the lab's up axis, overrides detection

    [[trials]]
    name = "static"
    files = ["static.c3d"]
    kind = "static"              # static (calibration) | motion

    [[trials]]
    name = "dive01"
    files = ["dive01.c3d"]
    kind = "motion"
    annotation = "dive01.submotions.csv"   # optional sub-motion annotation file

    [labels]                     # optional label map for every file of the session: raw -> label
    "RKNE_M" = "RKNEM"
    "RKNE#2" = "RKNEM"           # the 2nd point labeled RKNE (duplicated labels)
"""
from __future__ import annotations

import datetime as _dt
import re
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from core.atomic import atomic_write_text
from core.errors import newer_version_error, unknown_version_error
from core.paths import slug
from mocap_ingest.axes import parse_axis
from mocap_ingest.errors import ManifestError
from mocap_ingest.errors import ManifestVersionError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["MANIFEST_NAME", "MANIFEST_FORMAT", "MANIFEST_VERSION", "SEXES", "TRIAL_KINDS", "ManifestTrial",
           "SessionManifest", "check_label_map", "read_manifest", "write_manifest", "scan_session_folder"]

MANIFEST_NAME = "session.toml"
MANIFEST_FORMAT = "sportscap.session"
MANIFEST_VERSION = 1
SEXES = ("female", "male", "neutral")
TRIAL_KINDS = ("static", "motion")
_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")
_MAP_KEY = re.compile(r"^[^#\s][^#]{0,126}(#[1-9][0-9]{0,3})?$")   # 'RKNE_M', 'R.KNE#2', 'Derrick:RKNE'
_MAP_VALUE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._ -]{0,62}$")


def check_label_map(mapping: Any, *, where: str | Path | None = None, what: str = "[labels]") -> dict[str, str]:
    """A label map (raw label -> label) checked: a table of non-empty strings, keys optionally 'LABEL#n'
    (the n-th point labeled LABEL) or 'Subject:LABEL', values plain labels. ManifestError naming the entry."""
    if not isinstance(mapping, dict):
        raise ManifestError(f"{what} must be a table of \"raw label\" = \"label\"", path=where)
    out: dict[str, str] = {}
    for key, value in mapping.items():
        if not isinstance(key, str) or not _MAP_KEY.match(key.strip()):
            raise ManifestError(f"{what}: {key!r} is not a label (or LABEL#n for its n-th copy)", path=where)
        if not isinstance(value, str) or not _MAP_VALUE.match(value.strip()):
            raise ManifestError(f"{what}: {key!r} = {value!r}: the new label must be letters, digits, '.', '_', "
                                "'-' or spaces", path=where, hint='e.g. "RKNE_M" = "RKNEM"')
        out[key.strip()] = value.strip()
    return out


@dataclass(frozen=True)
class ManifestTrial:
    """One trial of a session: its files (relative to the session folder), kind and optional annotation."""

    name: str
    files: tuple[str, ...]
    kind: str = "motion"
    annotation: str | None = None

    def c3d_files(self) -> tuple[str, ...]:
        return tuple(f for f in self.files if f.lower().endswith(".c3d"))


@dataclass(frozen=True)
class SessionManifest:
    """A capture session. `folder` is where the manifest lives (None when built in memory)."""

    session_id: str
    date: str                     # ISO date, YYYY-MM-DD
    athlete: str                  # pseudonymous athlete id
    sex: str                      # female | male | neutral
    sport: str
    marker_set: str
    trials: tuple[ManifestTrial, ...] = ()
    up_axis: str | None = None    # lab up axis override ('+Z'), None = detect from the data
    notes: str = ""
    labels: dict[str, str] = field(default_factory=dict)  # [labels] label map, raw -> label (c3d_read)
    folder: Path | None = field(default=None, compare=False)

    def validate(self, *, where: str | Path | None = None, check_files: bool = False) -> SessionManifest:
        """Raise ManifestError naming the field when something is wrong; returns self."""
        def bad(msg: str, hint: str | None = None) -> ManifestError:
            return ManifestError(msg, path=where, hint=hint)

        if not _ID.match(self.session_id or ""):
            raise bad(f"session.id {self.session_id!r} is not a valid id", "letters, digits, '.', '_', '-'")
        try:
            _dt.date.fromisoformat(str(self.date))
        except ValueError:
            raise bad(f"session.date {self.date!r} is not an ISO date", "YYYY-MM-DD") from None
        if not _ID.match(self.athlete or ""):
            raise bad(f"session.athlete {self.athlete!r} is not a valid pseudonymous id", "e.g. A01")
        if self.sex not in SEXES:
            raise bad(f"session.sex {self.sex!r} must be one of {', '.join(SEXES)}")
        if not self.sport:
            raise bad("session.sport is empty")
        if not self.marker_set:
            raise bad("session.marker_set is empty")
        _check_marker_set(self.marker_set, self.folder, bad)
        if self.up_axis is not None:
            try:
                parse_axis(self.up_axis)
            except Exception:
                raise bad(f"session.up_axis {self.up_axis!r} is not an axis", "X, Y or Z with a sign, e.g. +Z") from None
        check_label_map(self.labels, where=where)
        names = [t.name for t in self.trials]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise bad(f"duplicated trial names {', '.join(dup)}")
        for t in self.trials:
            if not _ID.match(t.name or ""):
                raise bad(f"trial name {t.name!r} is not a valid id")
            if t.kind not in TRIAL_KINDS:
                raise bad(f"trial {t.name!r}: kind {t.kind!r} must be one of {', '.join(TRIAL_KINDS)}")
            if not t.c3d_files():
                raise bad(f"trial {t.name!r} lists no .c3d file")
            for f in t.files + ((t.annotation,) if t.annotation else ()):
                if Path(f).is_absolute() or ".." in Path(f).parts:
                    raise bad(f"trial {t.name!r}: file {f!r} must be relative to the session folder")
                if check_files and self.folder is not None and not (self.folder / f).is_file():
                    raise bad(f"trial {t.name!r}: file {f!r} does not exist in {self.folder}")
        return self

    def to_toml_dict(self) -> dict[str, Any]:
        session: dict[str, Any] = {"id": self.session_id, "date": str(self.date), "athlete": self.athlete,
                                   "sex": self.sex, "sport": self.sport, "marker_set": self.marker_set}
        if self.up_axis:
            session["up_axis"] = self.up_axis
        if self.notes:
            session["notes"] = self.notes
        trials = []
        for t in self.trials:
            d: dict[str, Any] = {"name": t.name, "files": list(t.files), "kind": t.kind}
            if t.annotation:
                d["annotation"] = t.annotation
            trials.append(d)
        out = {"format": MANIFEST_FORMAT, "version": MANIFEST_VERSION, "session": session, "trials": trials}
        if self.labels:
            out["labels"] = dict(self.labels)
        return out

    def to_json(self) -> dict[str, Any]:
        d = self.to_toml_dict()
        d["folder"] = str(self.folder) if self.folder else None
        return d


def _check_marker_set(value: str, folder: Path | None, bad) -> None:
    """marker_set is the fitter's layout: a standard name, or a layout file (relative to the session folder).

    Without a folder (a manifest built in memory) a relative file cannot be looked for: only an absolute
    one is checked then.
    """
    from body.markers import MARKER_SETS, check_marker_set
    from core.errors import SportscapError

    if value in MARKER_SETS or (folder is None and not Path(value).is_absolute() and Path(value).suffix):
        return
    try:
        check_marker_set(value, folder)
    except SportscapError as exc:
        where = f"{exc.path}: " if exc.path is not None and str(exc.path) != value else ""
        raise bad(f"session.marker_set {value!r}: {where}{exc.message}", exc.hint) from None


def _manifest_from_dict(data: dict[str, Any], where: Path) -> SessionManifest:
    fmt = data.get("format", MANIFEST_FORMAT)
    if fmt != MANIFEST_FORMAT:
        raise ManifestError(f"format {fmt!r} is not {MANIFEST_FORMAT!r}", path=where)
    version = data.get("version", MANIFEST_VERSION)
    if isinstance(version, int) and version > MANIFEST_VERSION:
        raise newer_version_error("manifest", version, str(MANIFEST_VERSION), path=where, cls=ManifestVersionError)
    if not isinstance(version, int) or version < 1:
        raise unknown_version_error("manifest", repr(version), str(MANIFEST_VERSION), path=where,
                                    cls=ManifestVersionError)
    s = data.get("session")
    if not isinstance(s, dict):
        raise ManifestError("missing [session] table", path=where)
    need = ("id", "date", "athlete", "sex", "sport", "marker_set")
    missing = [k for k in need if k not in s]
    if missing:
        raise ManifestError(f"[session] lacks {', '.join(missing)}", path=where)
    trials = []
    raw_trials = data.get("trials", [])
    if not isinstance(raw_trials, list):
        raise ManifestError("[[trials]] must be an array of tables", path=where)
    for i, t in enumerate(raw_trials):
        if not isinstance(t, dict) or "name" not in t or "files" not in t:
            raise ManifestError(f"trial #{i + 1} needs name and files", path=where)
        files = t["files"]
        if isinstance(files, str):
            files = [files]
        if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
            raise ManifestError(f"trial {t['name']!r}: files must be a list of strings", path=where)
        trials.append(ManifestTrial(name=str(t["name"]), files=tuple(files), kind=str(t.get("kind", "motion")),
                                    annotation=(str(t["annotation"]) if t.get("annotation") else None)))
    return SessionManifest(session_id=str(s["id"]), date=str(s["date"]), athlete=str(s["athlete"]),
                           sex=str(s["sex"]), sport=str(s["sport"]), marker_set=str(s["marker_set"]),
                           trials=tuple(trials), up_axis=(str(s["up_axis"]) if s.get("up_axis") else None),
                           notes=str(s.get("notes", "")), folder=where.parent,
                           labels=check_label_map(data.get("labels", {}), where=where))


def read_manifest(path: str | Path, *, check_files: bool = True) -> SessionManifest:
    """Read and validate a session.toml (or the one in folder `path`)."""
    path = Path(path)
    if path.is_dir():
        path = path / MANIFEST_NAME
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        from core.errors import MissingFileError

        raise MissingFileError("no session manifest", path=path,
                               hint="write one with 'sportscap session init FOLDER'") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ManifestError(f"not valid TOML ({' '.join(str(exc).split())})", path=path) from None
    return _manifest_from_dict(data, path).validate(where=path, check_files=check_files)


def write_manifest(manifest: SessionManifest, path: str | Path, *, overwrite: bool = False) -> Path:
    """Validate and write `manifest` atomically to `path` (a file or a folder); returns the file path."""
    import tomli_w

    path = Path(path)
    if path.is_dir() or path.suffix != ".toml":
        path = path / MANIFEST_NAME
    manifest.validate(where=path)
    text = tomli_w.dumps(manifest.to_toml_dict())
    try:
        atomic_write_text(path, text, overwrite=overwrite)
    except FileExistsError:
        raise ManifestError("a session manifest already exists", path=path, hint="pass --force to replace it") from None
    return path


# annotation files `session init` attaches to a C3D `<stem>.c3d`, in this order
ANNOTATION_SUFFIXES = (("submotions", ("csv", "json", "toml")), ("labels", ("csv", "json")))


def scan_session_folder(folder: str | Path, *, session_id: str | None = None, date: str | None = None,
                        athlete: str, sex: str, sport: str, marker_set: str,
                        up_axis: str | None = None) -> SessionManifest:
    """Build a manifest from the .c3d files in `folder` (not recursive): one trial per file.

    A file whose name contains 'static' or 'cal' is a static trial. An annotation file beside a C3D
    (`<stem>.submotions.csv|json|toml`, else `<stem>.labels.csv|json`, the name the priors stage uses beside
    an .npz fit) is attached to its trial.
    """
    from core.errors import MissingFileError

    folder = Path(folder)
    if not folder.is_dir():
        raise MissingFileError("no such folder", path=folder)
    c3ds = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() == ".c3d")
    if not c3ds:
        raise ManifestError("no .c3d files in the folder", path=folder)
    trials = []
    used: set[str] = set()
    for p in c3ds:
        name = slug(p.stem, "trial")
        base, n = name, 2
        while name in used:
            name, n = f"{base}-{n}", n + 1
        used.add(name)
        low = p.stem.lower()
        kind = "static" if ("static" in low or re.search(r"(^|[^a-z])cal", low)) else "motion"
        ann = next((f"{p.stem}.{kind_}.{ext}" for kind_, exts in ANNOTATION_SUFFIXES for ext in exts
                    if (folder / f"{p.stem}.{kind_}.{ext}").is_file()), None)
        trials.append(ManifestTrial(name=name, files=(p.name,), kind=kind, annotation=ann))
    sid = session_id or slug(folder.resolve().name, "session")
    m = SessionManifest(session_id=sid, date=date or _dt.date.today().isoformat(), athlete=athlete, sex=sex,
                        sport=sport, marker_set=marker_set, trials=tuple(trials), up_axis=up_axis, folder=folder)
    return m.validate(where=folder / MANIFEST_NAME)


def with_folder(manifest: SessionManifest, folder: Path) -> SessionManifest:
    """The same manifest, its relative paths resolved against `folder`."""
    return replace(manifest, folder=Path(folder))
