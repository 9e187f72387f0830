"""`sportscap session`: Create, list and inspect capture sessions (session.toml manifests and the store catalog)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from commands._common import JsonOption, StoreOption, group

HELP = "Create, list and inspect capture sessions."
app = group(HELP)


def _echo_json(data) -> None:
    typer.echo(json.dumps(data, indent=2, sort_keys=True, default=str))


@app.command("init")
def init(
    folder: Annotated[Path, typer.Argument(help="Session folder holding the .c3d files.")],
    sport: Annotated[str, typer.Option("--sport", help="Sport (diving, boxing, gymnastics, ...).")],
    athlete: Annotated[str, typer.Option("--athlete", help="Pseudonymous athlete id, e.g. A01 (never a name).")],
    sex: Annotated[str, typer.Option("--sex", help="female, male or neutral (picks the body model).")],
    marker_set: Annotated[str, typer.Option("--marker-set", help="The fitter's marker layout: a standard set (e.g. plug-in-gait-39, cmu-41) or a layout file.")],
    session_id: Annotated[Optional[str], typer.Option("--id", help="Session id (default: the folder name).")] = None,
    date: Annotated[Optional[str], typer.Option("--date", help="Capture date YYYY-MM-DD (default: today).")] = None,
    up_axis: Annotated[Optional[str], typer.Option("--up-axis", help="The lab's up axis (+Z, Y...) for every trial, instead of deciding it from the static trials.")] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing session.toml.")] = False,
    as_json: JsonOption = False,
) -> None:
    """Write FOLDER/session.toml listing every .c3d file in FOLDER as a trial."""
    from mocap_ingest.actions import session_init

    res = session_init(folder, sport=sport, athlete=athlete, sex=sex, marker_set=marker_set, session_id=session_id,
                       date=date, up_axis=up_axis, force=force)
    if as_json:
        return _echo_json(res.to_dict())
    m = res.manifest
    typer.echo(f"wrote {res.path}: session {m.session_id}, {len(m.trials)} trials "
               f"({sum(t.kind == 'static' for t in m.trials)} static)")


@app.command("list")
def list_(store: StoreOption = None, as_json: JsonOption = False) -> None:
    """List the sessions in the store."""
    from mocap_ingest.actions import session_list

    recs = session_list(store=store)
    if as_json:
        return _echo_json([r.to_json() for r in recs])
    if not recs:
        typer.echo("no sessions in the store ('sportscap ingest FOLDER' adds one)")
        return
    rows = [("session", "date", "athlete", "sport", "marker set", "trials")]
    rows += [(r.session_id, r.date or "-", r.athlete or "-", r.sport or "-", r.marker_set or "-", str(r.trials))
             for r in recs]
    _echo_table(rows, right=(5,))


@app.command("show")
def show(session_id: Annotated[str, typer.Argument(help="Session id (see 'session list').")],
         store: StoreOption = None, as_json: JsonOption = False) -> None:
    """Show one session and its trials (latest revision of each)."""
    from mocap_ingest.actions import session_show

    view = session_show(session_id, store=store)
    rec, trials = view.session, view.trials
    if as_json:
        return _echo_json(view.to_dict())
    typer.echo(f"session {rec.session_id}: date {rec.date or '-'}, athlete {rec.athlete or '-'}, sex {rec.sex or '-'}, "
               f"sport {rec.sport or '-'}, marker set {rec.marker_set or '-'}")
    frames = view.up_axes()  # the lab frame: one up axis per session, and how it was found
    for (axis, how), names in frames.items():
        typer.echo(f"  up axis {axis} ({how})" + (f": {', '.join(dict.fromkeys(names))}" if len(frames) > 1 else ""))
    rows = [("trial", "rev", "kind", "frames", "rate", "markers", "missing", "subject", "sha256")]
    for t in trials:
        d = t.summary.get("details", {})
        rows.append((t.trial_id, f"r{t.revision}", t.kind, str(t.frames), f"{t.rate_hz:g} Hz", str(t.markers),
                     f"{100 * t.missing:.1f}%", d.get("subject_id", t.subject) or "-", t.sha256[:12]))
    _echo_table(rows, right=(3, 4, 5, 6), indent="  ")


def _echo_table(rows: list[tuple[str, ...]], right: tuple[int, ...] = (), indent: str = "") -> None:
    """Plain columns, the first row a header; as wide as the widest cell (a long trial id keeps them aligned)."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        cells = [c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths))]
        typer.echo(indent + "  ".join(cells).rstrip())


def register(root: typer.Typer, name: str) -> None:
    root.add_typer(app, name=name, help=HELP)
