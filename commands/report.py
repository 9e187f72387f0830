"""`sportscap report`: render trial and prior reports (images, video, HTML) a technician reads at a glance."""
from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from commands._common import BodyModelOption, RegistryOption, StoreOption, group, render_progress

HELP = "Render trial and prior reports (images, HTML)."
app = group(HELP)

OutOption = Annotated[Optional[Path], typer.Option("--out", help="Folder for the report (default: ./reports/<name>).")]


@app.command("trial")
def trial(
    fit_or_trial: Annotated[str, typer.Argument(help="A fit id (fit-...) or a trial id (its newest fit).")],
    store: StoreOption = None,
    out: OutOption = None,
    body_model: BodyModelOption = "default",
    video_frames: Annotated[int, typer.Option(min=0, help="Frames in the turntable video, WebM (0: none).")] = 90,
) -> None:
    """Verdict (OK / check / redo) and what to do, contact sheet of the frames that matter, residual heatmap,
    turntable video (WebM), shape summary."""
    from reports.actions import report_trial

    with render_progress("render") as update:
        rep = report_trial(fit_or_trial, store=store, out=out, body_model=body_model, video_frames=video_frames,
                           progress=update)
    typer.echo(f"wrote {rep.html} ({len(rep.images)} images{', 1 video' if rep.video else ''})")


@app.command("prior")
def prior(
    spec: Annotated[str, typer.Argument(help="NAME@VERSION, NAME@latest, an artifact .h5 or an SMES .json.")],
    registry: RegistryOption = None,
    out: OutOption = None,
    body_model: BodyModelOption = "default",
) -> None:
    """Principal components at mean +-1 sd, explained variance vs general, held-out error vs K, frame counts."""
    from reports.actions import report_prior

    with render_progress("render") as update:
        rep = report_prior(spec, registry=registry, out=out, body_model=body_model, progress=update)
    typer.echo(f"wrote {rep.html} ({len(rep.images)} images)")


def register(root: typer.Typer, name: str) -> None:
    root.add_typer(app, name=name, help=HELP)
