"""`sportscap priors`: Build, publish, inspect and pull versioned sub-motion embedding spaces (PCA priors)."""
from __future__ import annotations

import typer

from commands._common import group

HELP = "Build, publish, inspect and pull motion priors."
app = group(HELP)


def register(root: typer.Typer, name: str) -> None:
    root.add_typer(app, name=name, help=HELP)
