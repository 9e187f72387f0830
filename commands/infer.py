"""`sportscap infer`: Run a trained network on a video or images: per-frame SMPL parameters, 2D joints, overlay."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from commands._common import JsonOption, RegistryOption

HELP = "Run a trained network on a video or images."


def infer(
    source: Annotated[Path, typer.Argument(help="A video file, an image, or a folder of images.")],
    run: Annotated[Path, typer.Option("--run", help="Training run folder (from 'sportscap train').")],
    out: Annotated[Path, typer.Option("--out", help="Output folder: smpl.npz and overlay.webm.")],
    submotion: Annotated[Optional[str], typer.Option(help="'auto' (the classifier decides) or a sub-motion name (default: the library's auto).")] = None,
    checkpoint: Annotated[Optional[str], typer.Option(help="best or last (default: the library's best).")] = None,
    device: Annotated[Optional[str], typer.Option(help="cpu or cuda (default: the library's cpu).")] = None,
    prior: Annotated[Optional[str], typer.Option("--prior", help="Refuse unless the run was trained with this prior.")] = None,
    no_overlay: Annotated[bool, typer.Option("--no-overlay", help="Skip the overlay video.")] = False,
    registry: RegistryOption = None,
    as_json: JsonOption = False,
) -> None:
    """Run a trained network on a video or images."""
    from core.options import given
    from trainer import infer as run_inference

    res = run_inference(source, run, out, prior=prior, registry=None if registry is None else str(registry),
                        overlay=not no_overlay, **given(submotion=submotion, device=device, checkpoint=checkpoint))
    if as_json:
        typer.echo(json.dumps({"npz": str(res.npz), "overlay": None if res.overlay is None else str(res.overlay),
                               "frames": res.frames, "submotions": dict(res.submotions)}, indent=2))
        return
    typer.echo(f"{res.frames} frames -> {res.npz}" + (f", {res.overlay}" if res.overlay else ""))
    typer.echo("frames per sub-motion: " + (", ".join(f"{k} {v}" for k, v in res.submotions.items() if v) or "none"))


def register(root: typer.Typer, name: str) -> None:
    root.command(name, help=HELP)(infer)
