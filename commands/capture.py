"""`sportscap capture`: Acquisition: sync/trigger box, reference cameras, ChArUco calibration, paired export."""
from __future__ import annotations

import typer

from commands._common import group

HELP = "Sync box, cameras, calibration, paired export."
app = group(HELP)


def register(root: typer.Typer, name: str) -> None:
    root.add_typer(app, name=name, help=HELP)
