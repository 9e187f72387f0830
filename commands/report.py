"""`sportscap report`: Render trial and prior reports (images, video, HTML) a technician can read at a glance."""
from __future__ import annotations

import typer

from commands._common import group

HELP = "Render trial and prior reports (images, HTML)."
app = group(HELP)


def register(root: typer.Typer, name: str) -> None:
    root.add_typer(app, name=name, help=HELP)
