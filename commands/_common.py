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
    Optional[str],  # str, not Path: Path('s3://b/p') would become 's3:/b/p'
    typer.Option("--registry", help="Prior registry: a folder, file:///PATH, s3://BUCKET/PREFIX or an https:// mirror "
                                    "(default: $SPORTSCAP_REGISTRY or the per-user data dir)."),
]
JsonOption = Annotated[bool, typer.Option("--json", help="Print machine-readable JSON instead of a table.")]
BodyModelOption = Annotated[
    str,
    typer.Option("--body-model", help="'default' (built-in, derived from Anny) or a path to an SMPL .pkl/.npz."),
]


@contextlib.contextmanager
def render_progress(label: str, enabled: bool = True) -> Iterator[Callable[[int, int], None]]:
    """Progress of one long step on stderr (`Steps`: a bar on a terminal, else the label once); yields
    `update(done, total)`."""
    with Steps(enabled=enabled, transient=True) as steps:
        def update(done: int, total: int) -> None:
            if not steps.started(label):
                steps.start(label, label, total)
            steps.update(label, done, info=f"{done}/{total}")

        yield update


def warn(message: str) -> None:
    """A warning for the person at the terminal: one `sportscap: warning: ...` line on stderr."""
    typer.echo(f"sportscap: warning: {' '.join(str(message).split())}", err=True)


class Rate:
    """Items per second since the first report (a step's first report is its start); `clock` for tests."""

    def __init__(self, clock: Callable[[], float] | None = None):
        import time

        self._clock = clock or time.monotonic
        self._first: tuple[float, int] | None = None

    def __call__(self, done: int) -> float | None:
        now = self._clock()
        if self._first is None:
            self._first = (now, done)
            return None
        t0, d0 = self._first
        return (done - d0) / (now - t0) if done > d0 and now > t0 else None


class Steps:
    """Progress of a command's long steps on stderr.

    On a terminal: one live bar per step, kept when it ends (`transient` drops it). Elsewhere (a log file, a
    pipe, a test): each step's line once when it starts and, if `finish` is given one, once when it ends; no
    bars, so a log stays readable. `enabled=False` (e.g. with --json) shows nothing.
    """

    def __init__(self, *, enabled: bool = True, transient: bool = False, console=None):
        from rich.console import Console

        self._console = console or Console(stderr=True)
        self._enabled = enabled
        self._live = enabled and self._console.is_terminal
        self._transient = transient
        self._bar = None
        self._tasks: dict[str, int] = {}
        self._seen: set[str] = set()

    def __enter__(self) -> "Steps":
        if self._live:
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            self._bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
                                 TimeRemainingColumn(), console=self._console, transient=self._transient)
            self._bar.start()
        return self

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.stop()

    def _line(self, text: str) -> None:
        if self._enabled and not self._live:
            self._console.print(text, markup=False, highlight=False, soft_wrap=True)

    def started(self, key: str) -> bool:
        return key in self._seen

    def start(self, key: str, text: str, total: int, info: str = "") -> None:
        self._seen.add(key)
        self._line(text)
        if self._bar is not None:
            self._tasks[key] = self._bar.add_task(text, total=total, info=info)

    def update(self, key: str, done: int, *, info: str | None = None, text: str | None = None) -> None:
        if self._bar is not None and key in self._tasks:
            fields = {} if info is None else {"info": info}
            self._bar.update(self._tasks[key], completed=done, **({"description": text} if text else {}), **fields)

    def finish(self, key: str, text: str | None = None, info: str | None = None) -> None:
        if text:
            self._line(text)
        if self._bar is not None and key in self._tasks:
            task = self._tasks.pop(key)
            total = next(t.total for t in self._bar.tasks if t.id == task)
            self._bar.update(task, completed=total, **({"description": text} if text else {}),
                             **({} if info is None else {"info": info}))
