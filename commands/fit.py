"""`sportscap fit`: Fit SMPL shape, marker placement and per-frame pose to stored trials (MoSh-like).

`sportscap fit TRIAL_OR_SESSION ...` runs the default command `run`; `show` and `export` are the others.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer
from typer.core import TyperGroup

from commands._common import BodyModelOption, JsonOption, Rate, Steps, StoreOption
from core.text import plain

HELP = "Fit SMPL shape and per-frame pose to stored trials."


class _DefaultRunGroup(TyperGroup):
    """A group whose first argument, when it is not one of its commands, goes to the default `run`."""

    def parse_args(self, ctx, args: list[str]) -> list[str]:
        if args and args[0] not in self.commands and args[0] not in ("--help", "-h"):
            args = ["run", *args]
        return super().parse_args(ctx, args)


app = typer.Typer(cls=_DefaultRunGroup, help=HELP + " Forms: sportscap fit TRIAL_OR_SESSION, fit show ID, fit export ID.", no_args_is_help=True, add_completion=False, rich_markup_mode=None)


@app.command("run")
def run(
    targets: Annotated[Optional[list[str]], typer.Argument(metavar="TRIAL_OR_SESSION...", help="Trial ids and/or session ids (every trial of it).")] = None,
    store: StoreOption = None,
    body_model: BodyModelOption = "default",
    layout: Annotated[Optional[str], typer.Option("--layout", help="Marker layout: a standard name or a layout file made for the body model (default: the session's marker_set; the best match only for files ingested without a session.toml).")] = None,
    workers: Annotated[Optional[int], typer.Option("--workers", help="Fit on a local Dask cluster of N worker processes (needs the dask extra).")] = None,
    scheduler: Annotated[Optional[str], typer.Option("--scheduler", help="Fit on an existing Dask cluster: its scheduler address, tcp://HOST:8786.")] = None,
    all_trials: Annotated[bool, typer.Option("--all", help="Every trial in the store that has no fit of this config yet.")] = False,
    as_json: JsonOption = False,
) -> None:
    """Fit the trial(s); resumes an interrupted fit; an identical earlier fit is reused (says 'unchanged')."""
    from core.errors import UserInputError
    from fit import FitConfig, fit_store

    cfg = FitConfig()
    if all_trials == bool(targets):
        raise UserInputError("name trials or sessions to fit, or give --all (not both)")
    if workers is not None and scheduler is None:
        from core.cluster import check_workers

        check_workers(workers)  # a bad --workers is refused before anything else is said
    _say_if_compiling(cfg)
    if workers is not None or scheduler is not None:
        return _run_cluster(targets or (), all_trials, store, body_model, layout, cfg, workers, scheduler, as_json)
    if all_trials or len(targets) > 1:  # one process, one target after the other
        from mocap_ingest.store import Store

        if all_trials:
            with Store.open(store, create=False) as st:
                targets = [s.session_id for s in st.sessions()]
        outcomes = [o for t in targets for o in fit_store(store, t, body_model=body_model, layout=layout, cfg=cfg)]
        return _print_outcomes(outcomes, as_json)
    target = targets[0]
    with Steps(enabled=not as_json) as steps:
        rates: dict[str, Rate] = {}
        calib = {"n": 0}

        def progress(trial_id: str, done: int, total: int) -> None:
            if trial_id not in rates:
                rates[trial_id] = Rate()
                again = f" (resumed: {done} done before)" if done else ""
                steps.start(trial_id, f"fitting {trial_id}: {total} frames{again}", total)
            steps.update(trial_id, done, info=_frames_info(done, total, rates[trial_id](done)))

        def calibration(text: str, done: int, total: int) -> None:
            key = f"calibration {calib['n']}"
            if done == 0:
                steps.start(key, text, total, info=f"step 0/{total}")
            elif done < total:
                steps.update(key, done, info=f"step {done}/{total}")
            else:
                steps.finish(key, text, info=f"step {done}/{total}")
                calib["n"] += 1

        outcomes = fit_store(store, target, body_model=body_model, layout=layout, cfg=cfg, progress=progress,
                             calibration=calibration)
    _print_outcomes(outcomes, as_json)


def _say_if_compiling(cfg) -> None:
    """One line before a silent minute: the first fit on a machine compiles the solver (numba's disk cache)."""
    if cfg.solver == "compiled":
        from fit.warmup import needs_compile

        if needs_compile():
            typer.echo("sportscap: note: first fit on this machine: compiling the fitter's solver (1-2 min, once; "
                       "later runs load it from the cache)", err=True)


def _run_cluster(targets, all_trials, store, body_model, layout, cfg, workers, scheduler, as_json) -> None:
    """`fit --workers N` / `--scheduler ADDR` (fit.distributed): one bar over the tasks, then the outcomes."""
    from core.errors import SportscapError
    from fit.distributed import fit_cluster

    where = scheduler or f"{workers} local worker processes"
    with Steps(enabled=not as_json) as steps:
        def progress(done: int, total: int) -> None:
            if not steps.started("cluster"):
                steps.start("cluster", f"fitting on {where}: {total} tasks", total)
            steps.update("cluster", done, info=f"{done}/{total} tasks")

        rep = fit_cluster(store, targets, all_trials=all_trials, body_model=body_model, layout=layout, cfg=cfg,
                          workers=workers, scheduler=scheduler, progress=progress)
    if as_json:
        typer.echo(json.dumps({"outcomes": [o.__dict__ for o in rep.outcomes], "failed": rep.failed,
                               "retried": rep.retried, "tasks": rep.tasks, "workers": rep.workers}, indent=2,
                              default=str))
    else:
        unchanged = [o for o in rep.outcomes if o.status == "unchanged"]
        fitted = [o for o in rep.outcomes if o.status != "unchanged"]
        _print_outcomes(fitted if all_trials else rep.outcomes, False)
        if all_trials and unchanged:
            typer.echo(f"{len(unchanged)} trials already fitted with this config (unchanged)")
        t = rep.tasks
        typer.echo(f"cluster: {rep.workers} workers; {t['stage1']} calibrations, {t['chunks']} chunks computed, "
                   f"{t['chunks_resumed']} chunks and {t['calibrations_reused']} calibrations resumed from the store")
        for line in rep.retried:
            typer.echo(f"retried: {line}")
        for tid, why in rep.failed.items():
            typer.echo(f"failed: {tid}: {why}", err=True)
    if rep.failed:
        raise SportscapError(f"{len(rep.failed)} of {len(rep.failed) + len(rep.outcomes)} trials failed "
                             "(listed above); the others are stored")


def _print_outcomes(outcomes, as_json: bool) -> None:
    if as_json:
        typer.echo(json.dumps([o.__dict__ for o in outcomes], indent=2, default=str))
        return
    for note in dict.fromkeys(n for o in outcomes for n in o.notes):  # each once, in order
        typer.echo(f"note: {note}")
    for o in outcomes:
        s = o.summary
        speed = f", {o.frames_per_s:,.0f} frames/s" if o.frames_per_s else ""
        typer.echo(f"{o.trial_id}: {o.status} -> {o.fit_id} ({o.frames} frames{speed}; residual median "
                   f"{_mm(s.get('residual_median_mm'))}, p95 {_mm(s.get('residual_p95_mm'))}; layout {s.get('layout')}"
                   + (f" from {s['layout_source']})" if s.get("layout_source") else ")"))


def _frames_info(done: int, total: int, fps: float | None) -> str:
    """'600/1200 frames, 523 frames/s' (no rate before a step has moved)."""
    return f"{done}/{total} frames" + (f", {fps:,.0f} frames/s" if fps else "")


def _mm(v) -> str:
    return "-" if v is None else f"{v:.1f} mm"


@app.command("show")
def show(
    fit_id: Annotated[str, typer.Argument(help="Fit id (from 'sportscap fit TRIAL').")],
    store: StoreOption = None,
    as_json: JsonOption = False,
) -> None:
    """Print a fit's quality summary."""
    from fit.actions import show as fit_show

    summary = fit_show(fit_id, store=store).to_dict()
    if as_json:
        typer.echo(json.dumps(summary, indent=2, default=str))
        return
    for key, value in summary.items():  # plain values: lists as 'a, b' ('none'), floats rounded, no reprs
        typer.echo(f"{key:28s} {plain(value)}")


@app.command("export")
def export(
    fit_id: Annotated[str, typer.Argument(help="Fit id.")],
    out: Annotated[Path, typer.Option("--out", help="Output file: .npz (AMASS) or .c3d (virtual markers).")],
    fmt: Annotated[Optional[str], typer.Option(
        "--format", help="amass or c3d (default: from the --out suffix; a mismatch is refused).")] = None,
    pose_width: Annotated[Optional[int], typer.Option(
        "--pose-width", help="AMASS poses: 156 (SMPL-H order, zero hands) or 72 (SMPL's 24 joints) (default: the library's 156).")] = None,
    store: StoreOption = None,
    body_model: BodyModelOption = "default",
    as_json: JsonOption = False,
) -> None:
    """Export a fit as AMASS .npz (Z-up, SMPL-H poses) or as C3D of the fitted virtual markers."""
    from fit.actions import export as fit_export

    res = fit_export(fit_id, out, fmt=fmt, store=store, body_model=body_model, pose_width=pose_width)
    info, path = res.to_dict(), res.path
    if as_json:
        typer.echo(json.dumps(info, indent=2))
        return
    if info["format"] == "amass":
        what = (f"AMASS, {info['frames']} frames at {info['rate_hz']:g} Hz, poses {info['frames']}x{info['pose_width']}, "
                f"{info['betas']} betas of {info['surface_model_type']}, gender {info['gender']}")
    else:
        what = f"C3D, {info['frames']} frames at {info['rate_hz']:g} Hz, {info['markers']} virtual markers"
    typer.echo(f"wrote {path} ({what})")


def register(root: typer.Typer, name: str) -> None:
    root.add_typer(app, name=name, help=HELP + " Forms: sportscap fit TRIAL_OR_SESSION, fit show ID, fit export ID.",
                   short_help=HELP)
