"""`sportscap ingest`: Ingest C3D files or session folders into the lab store (raw bytes kept, parsed, catalogued)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from commands._common import JsonOption, StoreOption

HELP = "Ingest C3D files or session folders into the lab store."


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
    workers: Annotated[Optional[int], typer.Option("--workers", help="Parse on a local Dask cluster of N worker processes (needs the dask extra); this process still writes the store.")] = None,
    scheduler: Annotated[Optional[str], typer.Option("--scheduler", help="Parse on an existing Dask cluster: its scheduler address, tcp://HOST:8786.")] = None,
    as_json: JsonOption = False,
) -> None:
    """Ingest files into the store; prints one row per trial; exits 1 if any file failed (the rest still go in)."""
    from commands._ingest_view import print_report, progress_bar
    from mocap_ingest.actions import ingest as run_ingest

    with progress_bar(enabled=not as_json) as progress:
        report = run_ingest(paths, store=store, up_axis=up_axis, allow_truncated=allow_truncated, timeout_s=timeout,
                            memory_mb=memory_mb, label_map=label_map or (), progress=progress, workers=workers,
                            scheduler=scheduler)
    if as_json:
        typer.echo(json.dumps(report.to_json(), indent=2, default=str))
    else:
        print_report(report)
        if report.workers:
            typer.echo(f"cluster: {report.workers} workers parsed the files; this process wrote the store")
        for line in report.retried:
            typer.echo(f"retried: {line}")
    if not report.ok:  # one line on stderr and exit 1 (cli.main turns SportscapError into both)
        from core.errors import SportscapError

        raise SportscapError(f"{len(report.failed)} of {len(report.results)} files failed (see above)")


def register(root: typer.Typer, name: str) -> None:
    root.command(name, help=HELP)(ingest)
