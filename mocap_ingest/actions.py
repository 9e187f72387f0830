"""One function per `sportscap ingest` / `sportscap session` command: what the CLI calls (parse there, work
here, print there). The batch ingest itself is `mocap_ingest.ingest.ingest_paths`."""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from core.errors import UserInputError
from mocap_ingest.ingest import IngestReport
from mocap_ingest.manifest import SessionManifest, check_label_map

__all__ = ["SessionInit", "SessionView", "ingest", "parse_label_map", "session_init", "session_list",
           "session_show"]


def parse_label_map(values: Iterable[str]) -> dict[str, str]:
    """--label-map values: 'OLD=NEW[,OLD=NEW...]' or a TOML file of "OLD" = "NEW" (top level or [labels])."""
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10
        import tomli as tomllib
    out: dict[str, str] = {}
    for value in values:
        path = Path(value)
        if "=" not in value and path.suffix.lower() == ".toml":
            try:
                doc = tomllib.loads(path.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
                raise UserInputError(f"cannot read the label map ({' '.join(str(exc).split())})", path=path) from None
            out.update(check_label_map(doc.get("labels", doc), where=path, what="label map"))
            continue
        pairs = {}
        for item in filter(None, (x.strip() for x in value.split(","))):
            old, eq, new = item.partition("=")
            if not eq:
                raise UserInputError(f"--label-map {item!r} is not OLD=NEW", hint="e.g. --label-map RKNE#2=RKNEM "
                                     "or --label-map labels.toml")
            pairs[old.strip().strip("'\"")] = new.strip().strip("'\"")
        out.update(check_label_map(pairs, what="--label-map"))
    return out


def ingest(paths: Sequence[str | Path], *, store: str | Path | None = None, up_axis: str | None = None,
           allow_truncated: bool = False, timeout_s: float | None = None, memory_mb: int | None = None,
           label_map: Iterable[str] = (), progress: Callable[[int, int, str], None] | None = None,
           workers: int | None = None, scheduler: str | None = None) -> IngestReport:
    """Ingest files and session folders into the store (created if absent); the report has one row per trial.

    label_map: --label-map values (`parse_label_map`). A bad axis or label map is refused before anything is
    opened or written. timeout_s / memory_mb None: the safe reader's defaults (`mocap_ingest.safe_read`).
    workers / scheduler: parse on a Dask cluster (`mocap_ingest.distributed`; the same store, the same report).
    """
    from mocap_ingest.axes import parse_axis
    from mocap_ingest.ingest import ingest_paths
    from mocap_ingest.store import Store

    if up_axis is not None:
        parse_axis(up_axis)
    labels = parse_label_map(label_map)
    if workers is not None or scheduler is not None:
        from core.cluster import check_workers
        from mocap_ingest.distributed import ingest_cluster

        if scheduler is None:
            check_workers(workers)  # before the store is opened
        with Store.open(store) as st:
            return ingest_cluster(paths, st, up_axis=up_axis, allow_truncated=allow_truncated, timeout_s=timeout_s,
                                  memory_mb=memory_mb, label_map=labels or None, workers=workers,
                                  scheduler=scheduler, progress=progress)
    with Store.open(store) as st:
        return ingest_paths(paths, st, up_axis=up_axis, allow_truncated=allow_truncated, timeout_s=timeout_s,
                            memory_mb=memory_mb, progress=progress, **({"label_map": labels} if labels else {}))


@dataclass(frozen=True)
class SessionInit:
    path: Path                   # the session.toml written
    manifest: SessionManifest

    def to_dict(self) -> dict[str, Any]:
        return {"path": str(self.path), **self.manifest.to_json()}


def _marker_set_ref(value: str, folder: Path) -> str:
    """`--marker-set FILE` names a file from the current folder; session.toml holds it relative to the session
    folder (when inside it, so the folder can move) or absolute."""
    from body.markers import MARKER_SETS

    path = Path(value).expanduser()
    if value in MARKER_SETS or not path.is_file():
        return value  # a name, or a path validation resolves against the session folder (or refuses)
    path = path.resolve()
    try:
        return path.relative_to(folder.resolve()).as_posix()
    except ValueError:
        return str(path)


def session_init(folder: str | Path, *, sport: str, athlete: str, sex: str, marker_set: str,
                 session_id: str | None = None, date: str | None = None, up_axis: str | None = None,
                 force: bool = False) -> SessionInit:
    """Write FOLDER/session.toml listing every .c3d file in FOLDER as a trial (`force`: replace one)."""
    from mocap_ingest.manifest import scan_session_folder, write_manifest

    folder = Path(folder)
    m = scan_session_folder(folder, session_id=session_id, date=date, athlete=athlete, sex=sex, sport=sport,
                            marker_set=_marker_set_ref(marker_set, folder), up_axis=up_axis)
    return SessionInit(write_manifest(m, folder, overwrite=force), m)


def session_list(*, store: str | Path | None = None) -> tuple:
    """The sessions in the store (`SessionRecord`s)."""
    from mocap_ingest.store import Store

    with Store.open(store, create=False) as st:
        return tuple(st.sessions())


@dataclass(frozen=True)
class SessionView:
    session: Any                 # SessionRecord
    trials: tuple                # TrialRecord, the latest revision of each

    def up_axes(self) -> dict[tuple[str, str], list[str]]:
        """(up axis, how it was found) -> the trial names stored in it: one entry when the session has one lab
        frame ('?' for trials ingested before it was kept)."""
        frames: dict[tuple[str, str], list[str]] = {}
        for t in self.trials:
            d = t.summary.get("details", {})
            how = (d.get("up_axis_session") or {}).get("how", "?")
            frames.setdefault((d.get("up_axis_found", "?"), how), []).append(t.name)
        return frames

    def to_dict(self) -> dict[str, Any]:
        return {"session": self.session.to_json(), "trials": [t.to_json() for t in self.trials]}


def session_show(session_id: str, *, store: str | Path | None = None) -> SessionView:
    """One session and its trials (latest revision of each)."""
    from mocap_ingest.store import Store

    with Store.open(store, create=False) as st:
        return SessionView(st.session(session_id), tuple(st.trials(session_id)))
