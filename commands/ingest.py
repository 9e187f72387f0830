"""`sportscap ingest`: Ingest C3D files or session folders into the lab store (raw bytes kept, parsed, catalogued)."""
from __future__ import annotations

import typer

from commands._common import group

HELP = "Ingest C3D files or session folders into the lab store."
app = group(HELP)


def register(root: typer.Typer, name: str) -> None:
    root.add_typer(app, name=name, help=HELP)
