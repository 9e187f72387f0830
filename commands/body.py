"""`sportscap body`: body models and marker layouts."""
from __future__ import annotations

import typer

from commands._common import group

HELP = "Body models and marker layouts."
app = group(HELP)


def register(root: typer.Typer, name: str) -> None:
    from commands import body_layout  # the `layout` command lives beside, owned with body/markers/

    body_layout.register(app)
    root.add_typer(app, name=name, help=HELP)
