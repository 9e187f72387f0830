"""`sportscap body layout`: write a marker layout derived for a body model (owned with body/markers/)."""
from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add the layout command(s) to the `body` group."""
