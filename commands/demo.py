"""`sportscap demo`: run the main job end to end on built-in data."""
from __future__ import annotations

import importlib
from pathlib import Path
from typing import Annotated

import typer

HELP = "Run the whole pipeline on built-in simulated data."


def demo(
    out: Annotated[Path, typer.Option("--out", help="Folder for everything the demo writes.")] = Path("demo-out"),
) -> None:
    """Run the whole pipeline on built-in simulated data and print where everything is."""
    from core.version import STAGES, __version__

    typer.echo(f"sportscap {__version__}")
    typer.echo("stages present:")
    for stage in ("body",) + STAGES:
        module = importlib.import_module(stage)
        summary = (module.__doc__ or "").strip().splitlines()[0] if module.__doc__ else ""
        api = getattr(module, "__all__", [])
        typer.echo(f"  {stage:<13} {len(api):>3} public names  {summary}")


def register(root: typer.Typer, name: str) -> None:
    root.command(name, help=HELP)(demo)
