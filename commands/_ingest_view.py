"""Terminal views shared by `sportscap ingest` and `sportscap session`: the per-file table and a progress bar."""
from __future__ import annotations

import contextlib
import sys
from pathlib import Path
from typing import Callable, Iterator


@contextlib.contextmanager
def progress_bar(*, enabled: bool = True, min_files: int = 4) -> Iterator[Callable[[int, int, str], None]]:
    """A rich progress bar on stderr for batches of at least `min_files` files (a no-op callback otherwise)."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    state: dict = {}
    console = Console(stderr=True)

    def update(done: int, total: int, current: str) -> None:
        if not enabled or total < min_files:
            return
        if "p" not in state:
            p = Progress(TextColumn("ingest"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                         TextColumn("{task.description}"), console=console, transient=True)
            p.start()
            state["p"], state["task"] = p, p.add_task("", total=total)
        state["p"].update(state["task"], completed=done, description=Path(current).name if current else "")

    try:
        yield update
    finally:
        if "p" in state:
            state["p"].stop()


def print_report(report) -> None:
    """The ingest table (one row per trial), then every failure again in one line each, then a summary."""
    from rich.console import Console
    from rich.table import Table

    console = Console(soft_wrap=False, width=max(Console().width, 160))
    table = Table(show_lines=False, pad_edge=False)
    for col, kw in (("file", {}), ("trial", {}), ("status", {}), ("frames", {"justify": "right"}),
                    ("rate", {"justify": "right"}), ("matched", {"justify": "right"}),
                    ("missing", {"justify": "right"}), ("unknown", {"justify": "right"}),
                    ("events", {"justify": "right"}), ("warnings / error", {"overflow": "fold"})):
        table.add_column(col, **kw)
    for r in report.rows:
        if r.status == "failed":
            err = (r.error or "").removeprefix(f"{r.file}: ")  # the file is in the first column
            table.add_row(Path(r.file).name, "", "[red]failed[/red]", "", "", "", "", "", "", err)
        else:
            table.add_row(Path(r.file).name, r.trial_id, r.status, str(r.frames), f"{r.rate_hz:g} Hz",
                          f"{r.matched}/{r.markers}", f"{100 * r.missing:.1f}%", str(r.unknown), str(r.events),
                          "; ".join(r.warnings))
    console.print(table)
    for res in report.failed:
        print(f"failed: {res.error}", file=sys.stderr)
    counts = ", ".join(f"{n} {k}" for k, n in sorted(report.counts().items()))
    mb = report.bytes_read / 1e6
    from core.text import count

    console.print(f"{count(len(report.results), 'file')}: {counts or 'nothing to do'} ({mb:.1f} MB in {report.seconds:.1f} s)")
