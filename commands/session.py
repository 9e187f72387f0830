"""`sportscap session`: Create, list and inspect capture sessions (session.toml manifests and the store catalog)."""
from __future__ import annotations

import typer

from commands._common import group

HELP = "Create, list and inspect capture sessions."
app = group(HELP)


def register(root: typer.Typer, name: str) -> None:
    root.add_typer(app, name=name, help=HELP)
