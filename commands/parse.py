"""`sportscap parse`: fine-grained action parsing (SportsCap Sec. 4.2): from a motion to its attributes and label."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, List, Optional

import typer

from commands._common import JsonOption, RegistryOption, group

HELP = "Action parsing: attributes and dive number of a motion."
app = group(HELP)


@app.command("simulate")
def simulate(
    out: Annotated[Path, typer.Argument(help="Data set file to write (.npz).")],
    athletes: Annotated[Optional[int], typer.Option("--athletes", min=1, max=99, help="Athletes, each doing every feasible dive (default: the library's 8).")] = None,
    seed: Annotated[Optional[int], typer.Option("--seed", help="Random seed (default: the library's 0).")] = None,
    first_athlete: Annotated[Optional[int], typer.Option("--first-athlete", min=0, help="Athlete ids start after this (keep train and test athletes apart; default: the library's 0).")] = None,
    repeats: Annotated[Optional[int], typer.Option("--repeats", min=1, max=20, help="Times each athlete does each dive (default: the library's 1).")] = None,
    through_fit: Annotated[bool, typer.Option("--through-fit", help="Through the real pipeline: C3D files with the simulator's faults -> ingest into --store -> fit; the rows are the fits' poses.")] = False,
    store: Annotated[Optional[Path], typer.Option("--store", help="With --through-fit: the store (and its simulated sessions beside it) to work in; a new folder is best.")] = None,
    with_truth: Annotated[bool, typer.Option("--with-truth", help="With --through-fit: also the same dives' true poses (rows with source 'truth').")] = False,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing file.")] = False,
    as_json: JsonOption = False,
) -> None:
    """Simulate dives from the FINA grammar (every feasible dive x athletes) and write a parsing data set."""
    from core.errors import UserInputError
    from core.options import given

    if out.exists() and not force:
        raise UserInputError("file exists", path=out, hint="pass --force to replace it")
    if (store is not None or with_truth) and not through_fit:
        raise UserInputError("--store and --with-truth go with --through-fit")
    seconds = None
    if through_fit:
        from simulate.dives import fit_parse_data

        if store is None:
            raise UserInputError("--through-fit needs --store DIR (the store and simulated sessions are kept there)")
        if first_athlete is not None or repeats is not None:
            raise UserInputError("--first-athlete and --repeats are for the direct path: through the fitter each "
                                 "seed draws its own athletes, once per dive")
        rep = fit_parse_data(out, work=store, with_truth=with_truth, **given(athletes=athletes, seed=seed))
        data, seconds = rep.data, {k: round(v, 1) for k, v in rep.seconds.items()}
    else:
        from simulate.dives import simulate_parse_data

        data = simulate_parse_data(out, **given(athletes=athletes, seed=seed, first_athlete=first_athlete,
                                                per_dive=repeats))
    info = {"file": str(out), "samples": len(data), "labels": len(set(data.label.tolist())),
            "athletes": len(set(data.athlete.tolist())), "sources": sorted(set(data.source.tolist()))}
    if seconds is not None:
        info["seconds"] = seconds
    if as_json:
        typer.echo(json.dumps(info, indent=2))
        return
    typer.echo(f"{info['samples']} dives ({info['labels']} dive numbers, {info['athletes']} athletes, "
               f"{'/'.join(info['sources'])}) -> {out}")
    if seconds is not None:
        typer.echo("seconds: " + ", ".join(f"{k} {v}" for k, v in seconds.items()))


@app.command("train")
def train(
    data: Annotated[List[Path], typer.Option("--data", help="Parsing data set(s) (from 'sportscap parse simulate'); repeat for several.")],
    out: Annotated[Path, typer.Option("--out", help="Model folder to write (parser.pt, training.json).")],
    prior: Annotated[Optional[str], typer.Option("--prior", help="Prior whose coefficients the P-stream reads: name@version, a prior .h5 or an SMES .json.")] = None,
    streams: Annotated[Optional[str], typer.Option("--streams", help="J, J+B or J+B+P (default: the library's J+B+P).")] = None,
    head: Annotated[Optional[str], typer.Option("--head", help="samb or blackbox (default: the library's samb).")] = None,
    epochs: Annotated[Optional[int], typer.Option("--epochs", min=1, help="Training epochs (default: the library's 30).")] = None,
    seed: Annotated[Optional[int], typer.Option("--seed", help="Random seed (default: the library's 0).")] = None,
    val_athletes: Annotated[int, typer.Option("--val-athletes", min=0, help="Hold out this many athletes and score them every epoch.")] = 0,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing model in OUT.")] = False,
    registry: RegistryOption = None,
    as_json: JsonOption = False,
) -> None:
    """Train the action parser (J/B/P streams, SAMB or black-box head)."""
    from core.options import given
    from parsing.api import train as train_parser

    def show(row: dict) -> None:
        if not as_json:
            val = f", held-out top-1 {row['val_top1']:.3f}" if "val_top1" in row else ""
            typer.echo(f"epoch {row['epoch']}: loss {row['loss']:.3f}, train top-1 {row['train_top1']:.3f}{val} "
                       f"({row['seconds']:.1f} s)", err=True)

    res = train_parser(data, out, prior=prior, registry=registry, val_athletes=val_athletes, force=force, progress=show,
                       **given(streams=streams, head=head, epochs=epochs, seed=seed))
    last = res.history[-1]
    if as_json:
        typer.echo(json.dumps({"model": str(out), "history": res.history, "step_seconds": res.step_seconds}, indent=2))
        return
    typer.echo(f"model -> {out} ({len(res.bundle.labels)} labels; last epoch train top-1 {last['train_top1']:.3f}; "
               f"{res.step_seconds * 1000:.0f} ms per step)")


@app.command("run")
def run(
    motion: Annotated[Path, typer.Argument(help="A fit (.h5), a fit export or 'sportscap infer' smpl.npz, or a simulator .truth.npz.")],
    model: Annotated[Optional[Path], typer.Option("--model", help="Model folder (from 'sportscap parse train'; default: $SPORTSCAP_PARSER).")] = None,
    prior: Annotated[Optional[str], typer.Option("--prior", help="The prior the model was trained with, if it moved (default: the recorded one).")] = None,
    registry: RegistryOption = None,
    as_json: JsonOption = False,
) -> None:
    """Print the motion's attributes with their probabilities and its label (the dive number)."""
    from parsing.api import run as run_parser

    res = run_parser(motion, model, prior=prior, registry=registry)
    p = res.prediction
    if as_json:
        typer.echo(json.dumps({"motion": str(motion), "frames": int(len(res.motion.poses)), "kind": res.motion.kind}
                              | p.to_dict(), indent=2))
        return
    for name, (value, prob) in p.attributes.items():
        typer.echo(f"{name:12s} {value:10s} {prob:6.1%}")
    typer.echo(f"{'label':12s} {p.label:10s} {p.label_probability:6.1%}"
               + (f"   (from the attributes: {p.label_from_attributes or 'no valid number'})"
                  if p.label_from_attributes != p.label else ""))


def register(root: typer.Typer, name: str) -> None:
    root.add_typer(app, name=name, help=HELP)
