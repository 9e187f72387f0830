"""`sportscap body`: Body models (SMPL-format files and the built-in default) and marker layouts."""
from __future__ import annotations

import typer

from commands._common import group

HELP = "Body models and marker layouts."
app = group(HELP)


def register(root: typer.Typer, name: str) -> None:
    root.add_typer(app, name=name, help=HELP)
