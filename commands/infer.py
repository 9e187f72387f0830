"""`sportscap infer`: Run a trained network on a video or images: per-frame SMPL parameters, 2D joints, overlay."""
from __future__ import annotations

import typer

from commands._common import group

HELP = "Run a trained network on a video or images."
app = group(HELP)


def register(root: typer.Typer, name: str) -> None:
    root.add_typer(app, name=name, help=HELP)
