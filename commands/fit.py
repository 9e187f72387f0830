"""`sportscap fit`: Fit SMPL shape, marker placement and per-frame pose to stored trials (MoSh-like)."""
from __future__ import annotations

import typer

from commands._common import group

HELP = "Fit SMPL shape and per-frame pose to stored trials."
app = group(HELP)


def register(root: typer.Typer, name: str) -> None:
    root.add_typer(app, name=name, help=HELP)
