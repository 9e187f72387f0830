"""Shared pieces of the command modules: group factory and option aliases used by several groups."""
from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Annotated, Callable, Iterator, Optional

import typer


def group(help: str) -> typer.Typer:
    """A command group as every module makes it: no completion, plain help, help when called bare."""
    return typer.Typer(help=help, no_args_is_help=True, add_completion=False, rich_markup_mode=None)


StoreOption = Annotated[
    Optional[Path],
    typer.Option("--store", help="Lab store folder (default: $SPORTSCAP_STORE or the per-user data dir)."),
]
RegistryOption = Annotated[
    Optional[Path],
    typer.Option("--registry", help="Prior registry folder (default: $SPORTSCAP_REGISTRY or the per-user data dir)."),
]
JsonOption = Annotated[bool, typer.Option("--json", help="Print machine-readable JSON instead of a table.")]
BodyModelOption = Annotated[
    str,
    typer.Option("--body-model", help="'default' (built-in, derived from Anny) or a path to an SMPL .pkl/.npz."),
]


@contextlib.contextmanager
def render_progress(label: str) -> Iterator[Callable[[int, int], None]]:
    """A rich progress bar on stderr; yields `update(done, total)`. Silent when stderr is not a terminal."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    console = Console(stderr=True)
    if not console.is_terminal:
        yield lambda done, total: None
        return
    with Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                  console=console, transient=True) as bar:
        task = bar.add_task(label, total=None)

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        yield update
