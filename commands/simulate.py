"""`sportscap simulate`: Simulate capture sessions (virtual Vicon on the built-in body) with ground truth."""
from __future__ import annotations

import typer

from commands._common import group

HELP = "Simulate capture sessions with ground truth."
app = group(HELP)


def register(root: typer.Typer, name: str) -> None:
    root.add_typer(app, name=name, help=HELP)
