"""`sportscap train`: Train the monocular motion embedding network against a prior from the registry."""
from __future__ import annotations

import typer

from commands._common import group

HELP = "Train the motion embedding network on a prior."
app = group(HELP)


def register(root: typer.Typer, name: str) -> None:
    root.add_typer(app, name=name, help=HELP)
