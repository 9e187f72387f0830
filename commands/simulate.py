"""`sportscap simulate`: Simulate capture sessions (virtual Vicon on the built-in body) with ground truth."""
from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from commands._common import BodyModelOption, JsonOption, group
from core.text import count

HELP = "Simulate capture sessions with ground truth."
app = group(HELP)


@app.command("session")
def session(
    out: Annotated[Path, typer.Argument(help="Folder to write (one session folder per athlete inside).")],
    # defaults: simulate_session's and FaultConfig's own (the help says them; the command restates none)
    sport: Annotated[Optional[str], typer.Option("--sport", help="diving | boxing | gymnastics (default: the library's diving).")] = None,
    athletes: Annotated[Optional[int], typer.Option("--athletes", min=1, max=99, help="Number of athletes (default: the library's 3).")] = None,
    trials: Annotated[Optional[int], typer.Option("--trials", min=0, max=99, help="Motion trials per athlete (default: the library's 4).")] = None,
    seed: Annotated[Optional[int], typer.Option("--seed", help="Random seed, same seed same files (default: the library's 0).")] = None,
    marker_set: Annotated[Optional[str], typer.Option("--marker-set", help="plug-in-gait-39 | cmu-41 | a layout file (default: the library's plug-in-gait-39).")]
    = None,
    faults: Annotated[bool, typer.Option("--faults/--no-faults", help="Noise, gaps, swaps, ghosts (or clean).")]
    = True,
    noise_mm: Annotated[Optional[float], typer.Option("--noise-mm", help="Marker noise, mm per axis (default: the library's 1.5, simulate.FaultConfig).")] = None,
    gap_rate: Annotated[Optional[float], typer.Option("--gap-rate", help="Share of missing samples, occlusion incl. (default: the library's 0.08).")] = None,
    swap_rate: Annotated[Optional[float], typer.Option("--swap-rate", help="Share of frames inside a label swap (default: the library's 0.01).")] = None,
    ghost_rate: Annotated[Optional[float], typer.Option("--ghost-rate", help="Mean ghost points per frame (default: the library's 0.5).")] = None,
    static: Annotated[Optional[bool], typer.Option("--static/--no-static", help="A static calibration trial first (default: the library's yes).")] = None,
    body_model: BodyModelOption = "default",
    force: Annotated[bool, typer.Option("--force", help="Replace an earlier simulation in OUT.")] = False,
    json_out: JsonOption = False,
) -> None:
    """Write simulated C3D trials, sub-motion annotations, session.toml manifests and ground truth."""
    import dataclasses
    import json

    from core.options import given
    from simulate import FaultConfig, simulate_session

    cfg = (dataclasses.replace(FaultConfig(), **given(noise_mm=noise_mm, gap_rate=gap_rate, swap_rate=swap_rate,
                                                      ghost_rate=ghost_rate))
           if faults else FaultConfig.clean())
    sim = simulate_session(out, faults=cfg, body_model=body_model, overwrite=force,
                           **given(sport=sport, athletes=athletes, trials=trials, seed=seed, marker_set=marker_set,
                                   static=static))
    from mocap_ingest.manifest import read_manifest

    ids = [read_manifest(d / "session.toml", check_files=False).session_id for d in sim.session_dirs]
    if json_out:
        typer.echo(json.dumps({"out": str(sim.out_dir), "sessions": [str(p) for p in sim.session_dirs],
                               "session_ids": ids,
                               "frames": sim.num_frames, "seconds": round(sim.seconds, 2),
                               "trials": [{"trial": t.trial, "move": t.move, "frames": t.num_frames,
                                           "c3d": str(t.c3d), "truth": str(t.truth), "gap_rate": round(t.gap_rate, 4),
                                           "swaps": len(t.swaps), "ghosts": t.ghost_count} for t in sim.trials]},
                              indent=1))
        return
    for t in sim.trials:
        typer.echo(f"{t.trial:<22} {t.move:<40} {t.num_frames:>5} frames  gaps {100 * t.gap_rate:4.1f}%  "
                   f"swaps {len(t.swaps)}  ghosts {t.ghost_count}")
    typer.echo(f"{count(len(sim.trials), 'trial')}, {sim.num_frames} frames in {sim.seconds:.1f} s -> "
               f"{count(len(sim.session_dirs), 'session folder')} under {sim.out_dir}")
    typer.echo("session ids (for 'sportscap fit ID' and 'sportscap session show ID' once ingested):")
    for sid, folder in zip(ids, sim.session_dirs):
        typer.echo(f"  {sid}  {folder}")
    typer.echo(f"next: sportscap ingest {' '.join(str(d) for d in sim.session_dirs)}")


@app.command("preview")
def preview(
    truth: Annotated[Path, typer.Argument(help="A simulated trial's .truth.npz.")],
    out: Annotated[Path, typer.Argument(help="PNG to write.")],
    per_submotion: Annotated[Optional[int], typer.Option("--per-submotion", min=1, max=12, help="Frames per sub-motion (default: the library's 3).")] = None,
    body_model: BodyModelOption = "default",
) -> None:
    """Render the true body and markers at a few frames of every sub-motion into one PNG (off screen)."""
    from body.loaders import load_body_model
    from core.options import given
    from simulate import load_truth
    from simulate.preview import render_contact_sheet

    path = render_contact_sheet(load_truth(truth), load_body_model(body_model), out, views=("side", "front"),
                                **given(per_submotion=per_submotion))
    typer.echo(f"wrote {path}")


def register(root: typer.Typer, name: str) -> None:
    root.add_typer(app, name=name, help=HELP)
