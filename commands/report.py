"""`sportscap report`: render trial and prior reports (images, video, HTML) a technician reads at a glance."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from commands._common import BodyModelOption, JsonOption, RegistryOption, StoreOption, group, render_progress
from core.text import count

HELP = "Render trial and prior reports (images, HTML)."
app = group(HELP)

OutOption = Annotated[Optional[Path], typer.Option("--out", help="Folder for the report (default: ./reports/<name>).")]


@app.command("trial")
def trial(
    fit_or_trial: Annotated[str, typer.Argument(help="A fit id (fit-...) or a trial id (its newest fit).")],
    store: StoreOption = None,
    out: OutOption = None,
    body_model: BodyModelOption = "default",
    video_frames: Annotated[Optional[int], typer.Option(min=0, help="Frames in the turntable video, WebM, 0: none (default: the library's 90).")] = None,
    as_json: JsonOption = False,
) -> None:
    """Verdict (OK / check / redo) and what to do, contact sheet of the frames that matter, residual heatmap,
    turntable video (WebM), shape summary."""
    from core.options import given
    from reports.actions import report_json, report_trial

    with render_progress(f"rendering the report of {fit_or_trial}", enabled=not as_json) as update:
        rep = report_trial(fit_or_trial, store=store, out=out, body_model=body_model, progress=update,
                           **given(video_frames=video_frames))
    if as_json:
        typer.echo(json.dumps(report_json(rep), indent=2))
        return
    # the verdict first: what a technician reads to decide; each finding's what-to-do is on the page
    typer.echo(f"verdict {rep.verdict.headline}")
    for f in rep.verdict.findings:
        typer.echo(f"  {f.level}: {f.what}")
    typer.echo(f"wrote {rep.html} ({count(len(rep.images), 'image')}{', 1 video' if rep.video else ''})"
               + (" - what to do about each finding is at the top of the page" if rep.verdict.findings else ""))


@app.command("prior")
def prior(
    spec: Annotated[str, typer.Argument(help="NAME@VERSION, NAME@latest, an artifact .h5 or an SMES .json.")],
    registry: RegistryOption = None,
    out: OutOption = None,
    body_model: BodyModelOption = "default",
    as_json: JsonOption = False,
) -> None:
    """Principal components at mean +-1 sd, explained variance vs general, held-out error vs K, frame counts."""
    from reports.actions import report_json, report_prior

    with render_progress(f"rendering the report of {spec}", enabled=not as_json) as update:
        rep = report_prior(spec, registry=registry, out=out, body_model=body_model, progress=update)
    if as_json:
        typer.echo(json.dumps(report_json(rep), indent=2))
        return
    typer.echo(f"wrote {rep.html} ({count(len(rep.images), 'image')})")


def register(root: typer.Typer, name: str) -> None:
    root.add_typer(app, name=name, help=HELP)
