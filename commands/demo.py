"""`sportscap demo`: run the main job end to end on built-in data."""
from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

HELP = "Run the whole pipeline on built-in simulated data."


def demo(
    out: Annotated[Path, typer.Option("--out", help="Folder for everything the demo writes.")] = Path("demo-out"),
    athletes: Annotated[Optional[int], typer.Option(min=1, help="Simulated athletes (default: the library's 3).")] = None,
    dives: Annotated[Optional[int], typer.Option(min=1, help="Dives per athlete, plus one static trial each (default: the library's 4).")] = None,
    seed: Annotated[Optional[int], typer.Option(help="Seed of the simulation (default: the library's 0).")] = None,
) -> None:
    """Simulate a diving session, ingest it, fit it, build and publish diving@0.1.0, write the reports."""
    from body.loaders.summary import summarize_body_model
    from core.options import given
    from core.version import __version__
    from pipeline import run_demo
    from priors.pca import DEFAULT_VARIANCE  # the variance the demo's build keeps (BuildConfig's default)

    typer.echo(f"sportscap {__version__}")
    s = summarize_body_model("default")
    typer.echo(f"body model: {s.model_id} ({s.vertices} vertices, {s.joints} joints, {s.betas} betas, "
               f"{s.height_m:.3f} m at beta=0; {s.licence.splitlines()[0][:80]})")
    res = run_demo(out, say=typer.echo, **given(athletes=athletes, dives=dives, seed=seed))
    h, t = res.headline, res.timings_s
    typer.echo("")
    typer.echo(f"store      {res.store}")
    typer.echo(f"registry   {res.registry}  ({res.prior}, digest {h['prior_digest'][:16]}, {h['prior_status']})")
    for p in res.trial_reports:
        typer.echo(f"report     {p}")
    typer.echo(f"report     {res.prior_report}")
    typer.echo(f"fitted {h['trials']} trials, {h['frames_fitted']} frames; marker residual median "
               f"{h['residual_median_mm']:.1f} mm (mean over trials), worst trial p95 {h['residual_p95_mm']:.1f} mm")
    typer.echo(f"components ({100 * DEFAULT_VARIANCE:g} % variance): " + ", ".join(f"{m} {k}" for m, k in h["components"].items()))
    if h["k_for_general_error"]:
        typer.echo(f"held-out athlete(s) {', '.join(h['held_out'])}: components each sub-motion's own space needs "
                   "for the general space's error at its K: "
                   + ", ".join(f"{m} {own if own is not None else '>max'} vs {gen}"
                               for m, (own, gen) in h["k_for_general_error"].items()))
    typer.echo("time: " + ", ".join(f"{k} {v:.1f} s" for k, v in t.items()))


def register(root: typer.Typer, name: str) -> None:
    root.command(name, help=HELP)(demo)
