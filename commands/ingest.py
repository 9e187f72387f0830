"""`sportscap ingest`: Ingest C3D files or session folders into the lab store (raw bytes kept, parsed, catalogued)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from commands._common import JsonOption, StoreOption

HELP = "Ingest C3D files or session folders into the lab store."


def _label_map(values: list[str]) -> dict[str, str]:
    """--label-map values: 'OLD=NEW[,OLD=NEW...]' or a TOML file of "OLD" = "NEW" (top level or [labels])."""
    import sys

    from core.errors import UserInputError
    from mocap_ingest.manifest import check_label_map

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


def ingest(
    paths: Annotated[list[Path], typer.Argument(help="C3D files and/or session folders (with or without session.toml).")],
    store: StoreOption = None,
    up_axis: Annotated[Optional[str], typer.Option("--up-axis", help="The lab's up axis (+Z, Y, ...) for every trial, instead of deciding it once per session from the data.")] = None,
    allow_truncated: Annotated[bool, typer.Option("--allow-truncated", help="Keep the frames of files shorter than their header says.")] = False,
    timeout: Annotated[Optional[float], typer.Option("--timeout", help="Seconds the parser may spend on one file (default: the library's 30 s, mocap_ingest.safe_read.DEFAULT_TIMEOUT_S).")] = None,
    memory_mb: Annotated[Optional[int], typer.Option("--memory-mb", help="Memory cap of the parser process, MB (default: the library's 2048, mocap_ingest.safe_read.DEFAULT_MEMORY_MB).")] = None,
    label_map: Annotated[Optional[list[str]], typer.Option(
        "--label-map", help="Rename labels: OLD=NEW[,OLD=NEW] (LABEL#2 = its 2nd copy) or a TOML file of "
        "\"OLD\" = \"NEW\"; over session.toml's [labels]. Repeatable.")] = None,
    as_json: JsonOption = False,
) -> None:
    """Ingest files into the store; prints one row per trial; exits 1 if any file failed (the rest still go in)."""
    from commands._ingest_view import print_report, progress_bar
    from mocap_ingest.axes import parse_axis
    from mocap_ingest.ingest import ingest_paths
    from mocap_ingest.store import Store

    if up_axis is not None:
        parse_axis(up_axis)  # a bad axis is a usage error before anything is opened or written

    labels = _label_map(label_map or [])
    with Store.open(store) as st, progress_bar(enabled=not as_json) as progress:
        report = ingest_paths(paths, st, up_axis=up_axis, allow_truncated=allow_truncated, timeout_s=timeout,
                              memory_mb=memory_mb, progress=progress, **({"label_map": labels} if labels else {}))
    if as_json:
        typer.echo(json.dumps(report.to_json(), indent=2, default=str))
    else:
        print_report(report)
    if not report.ok:  # one line on stderr and exit 1 (cli.main turns SportscapError into both)
        from core.errors import SportscapError

        raise SportscapError(f"{len(report.failed)} of {len(report.results)} files failed (see above)")


def register(root: typer.Typer, name: str) -> None:
    root.command(name, help=HELP)(ingest)
