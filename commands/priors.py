"""`sportscap priors`: Build, publish, inspect and pull versioned sub-motion embedding spaces (PCA priors)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from commands._common import BodyModelOption, JsonOption, RegistryOption, StoreOption, group, warn
from core.text import ordinal, plain

HELP = "Build, publish, inspect and pull motion priors."
app = group(HELP)

SpecArg = Annotated[str, typer.Argument(help="NAME@VERSION, NAME@latest, an artifact .h5 or an SMES .json.")]


def _echo_json(data) -> None:
    typer.echo(json.dumps(data, indent=2, sort_keys=True, default=str))


@app.command("build")
def build(
    sport: Annotated[str, typer.Option("--sport", help="Sport whose taxonomy labels the bins (diving, boxing, gymnastics).")],
    name: Annotated[str, typer.Option("--name", help="Prior name, e.g. diving.")],
    version: Annotated[str, typer.Option("--version", help="Semantic version, e.g. 1.0.0.")],
    store: StoreOption = None,
    fits: Annotated[Optional[Path], typer.Option("--fits", help="Folder of AMASS-style .npz fits (instead of --store).")] = None,
    representation: Annotated[Optional[str], typer.Option("--representation", help="smpl_body, smpl_full, joints3d or joints2d (default: the library's smpl_body).")] = None,
    variance: Annotated[Optional[float], typer.Option("--variance", help="Share of variance K must explain, in (0, 1] (default: the library's 0.95, priors.pca.DEFAULT_VARIANCE).")] = None,
    components: Annotated[Optional[int], typer.Option("--components", help="Fixed K (overrides --variance).")] = None,
    stride: Annotated[Optional[int], typer.Option("--stride", help="Keep every n-th frame (default: the library's 1).")] = None,
    mirror: Annotated[bool, typer.Option("--mirror", help="Add left/right mirrored frames.")] = False,
    max_residual_mm: Annotated[Optional[float], typer.Option("--max-residual-mm", help="Quality gate: max fit residual (default: the library's 30 mm, priors.bins.GateConfig).")] = None,
    max_outlier_frac: Annotated[Optional[float], typer.Option("--max-outlier-frac", help="Quality gate: max outlier share (default: the library's 0.25, priors.bins.GateConfig).")] = None,
    held_out: Annotated[Optional[list[str]], typer.Option("--held-out", help="Athlete (with --split-by trial: trial id) held out for evaluation (repeat).")] = None,
    split_by: Annotated[Optional[str], typer.Option("--split-by", help="Hold out whole athletes, or trials, for one-athlete data (default: the library's athlete).")] = None,
    default_label: Annotated[Optional[str], typer.Option("--default-label", help="Sub-motion of trials no other source labels.")] = None,
    taxonomy: Annotated[Optional[str], typer.Option("--taxonomy", help="Taxonomy .toml (default: the sport's built-in one).")] = None,
    parent: Annotated[str, typer.Option("--parent", help="Version this one derives from.")] = "",
    body_model: BodyModelOption = "default",
    registry: RegistryOption = None,
    out: Annotated[Optional[Path], typer.Option("--out", help="Write the artifact here instead of publishing it.")] = None,
    as_json: JsonOption = False,
) -> None:
    """Build sub-motion PCA spaces and publish them.

    Per-sub-motion and general spaces from fits, evaluated on held-out athletes (or trials).
    """
    from priors.actions import build as do_build
    from priors.evaluate import format_evaluation

    res = do_build(sport=sport, name=name, version=version, fits=fits, store=store, representation=representation,
                   variance=variance, n_components=components, stride=stride, mirror=mirror,
                   max_residual_mm=max_residual_mm, max_outlier_frac=max_outlier_frac,
                   held_out=tuple(held_out) if held_out else None, split_by=split_by, default_label=default_label,
                   taxonomy=taxonomy,
                   parent_version=parent, body_model=body_model, registry=registry, out=out)
    if as_json:
        return _echo_json(res.to_dict())
    d = res.to_dict()
    typer.echo(f"{d['name']}@{d['version']} {d['status']}: {d['path']} ({d['digest'][:19]}...)")
    width = max([12] + [len(m) for m in d["spaces"]])
    for m, s in d["spaces"].items():
        explained = "n/a" if s["explained"] is None else f"{s['explained']:.3f}"
        typer.echo(f"  {m:>{width}}: K={s['k']:<3} frames={s['n_frames']:<8} explained={explained}")
    typer.echo("  " + _frames_line(d["binning"], stride))
    typer.echo(format_evaluation(res.artifact.evaluation))
    for w in res.warnings:
        warn(w)


# why binning leaves a frame out, as `priors build` says it (BinningReport.dropped's keys)
_DROPPED = {"nan": "without a pose (NaN)", "invalid": "the fit marks invalid",
            "residual": "over --max-residual-mm", "outliers": "over --max-outlier-frac",
            "unlabeled": "without a sub-motion label"}


def _frames_line(binning: dict, stride: int | None) -> str:
    """'frames: 579 read, 568 kept; dropped: 11 without a pose (NaN)' (no dict repr, zero counts left out)."""
    dropped = binning.get("dropped", {})
    total = int(binning.get("total_frames", 0))
    kept = total - sum(int(n) for n in dropped.values())
    parts = [f"{n} {_DROPPED.get(k, k)}" for k, n in dropped.items() if n and k != "stride"]
    if dropped.get("stride"):  # frames fall between strides only when --stride was given
        parts.append(f"{dropped['stride']} between strides (every {ordinal(stride)} frame kept)")
    mirrored = " (+ as many mirrored)" if binning.get("mirrored") else ""
    return f"frames: {total} read, {kept} kept{mirrored}; dropped: {', '.join(parts) or 'none'}"


@app.command("list")
def list_(registry: RegistryOption = None, as_json: JsonOption = False) -> None:
    """List published priors."""
    from priors.remote import open_registry

    reg = open_registry(registry)
    recs = reg.records()
    offline = getattr(reg, "offline_reason", None)  # a URL registry that did not answer: its cached records
    if offline is not None:
        warn(f"registry {registry} cannot be reached ({offline}); listing what this machine has cached from it")
    if as_json:
        return _echo_json([r.to_dict() for r in recs])
    if not recs:
        typer.echo("nothing cached from this registry" if offline is not None else
                   "no priors published in this registry ('sportscap priors build' publishes one)")
        return
    width = max(len(r.spec) for r in recs)
    typer.echo(f"{'prior':<{width}}  {'representation':<14}  {'digest':<19}  published")
    for r in recs:
        dep = f"  DEPRECATED: {r.deprecated}" if r.deprecated else ""
        typer.echo(f"{r.spec:<{width}}  {r.representation:<14}  {r.content_digest[:19]}  {r.published_utc}{dep}")


@app.command("show")
def show(spec: SpecArg, registry: RegistryOption = None, as_json: JsonOption = False) -> None:
    """Show a prior's metadata, spaces and evaluation."""
    from priors.actions import show as do_show
    from priors.evaluate import format_evaluation

    d = do_show(spec, registry)
    if as_json:
        return _echo_json(d)
    for key in ("name", "version", "digest", "schema_version", "representation", "units", "origin",
                "body_model_id", "body_model_digest", "taxonomy", "code_version", "created_utc", "parent_version"):
        typer.echo(f"{key:<18} {plain(d[key])}")
    width = max([18] + [len(m) + 7 for m in d["spaces"]])  # a long sub-motion name keeps the columns
    for m, s in d["spaces"].items():
        typer.echo(f"{'space ' + m:<{width}} K={s['k']:<3} frames={s['n_frames']:<8} eigenvalues={s['eigenvalue_kind']}")
    typer.echo(format_evaluation(d["evaluation"]))


@app.command("pull")
def pull(spec: Annotated[str, typer.Argument(help="NAME@VERSION or NAME@latest.")],
         to: Annotated[Path, typer.Option("--to", help="Folder to copy the artifact into.")],
         registry: RegistryOption = None, as_json: JsonOption = False) -> None:
    """Copy a published prior into a folder.

    The bytes and the content digest are checked first.
    """
    from priors.remote import open_registry

    path = open_registry(registry).pull(spec, to)
    _echo_json({"spec": spec, "path": str(path)}) if as_json else typer.echo(str(path))


@app.command("verify")
def verify(file: Annotated[Path, typer.Argument(help="Artifact .h5 file.")], registry: RegistryOption = None,
           as_json: JsonOption = False) -> None:
    """Check an artifact's content digest, and its bytes against the registry.

    Exits 1 when the recomputed digest does not match the stored one, or when the registry publishes the
    same name@version with other bytes (sha256).
    """
    from priors.actions import verify as do_verify

    d = do_verify(file, registry)
    if as_json:
        return _echo_json(d)
    extra = "" if d["registry"] is None else "; registry: same bytes as the published one"
    typer.echo(f"{file}: ok, {d['name']}@{d['version']} {d['digest']}{extra}")


@app.command("diff")
def diff(a: SpecArg, b: SpecArg, registry: RegistryOption = None, as_json: JsonOption = False) -> None:
    """Compare two priors space by space.

    Principal angles between subspaces, variance and frame-count changes.
    """
    from priors.actions import diff as do_diff
    from priors.diff import format_diff

    d = do_diff(a, b, registry)
    _echo_json(d) if as_json else typer.echo(format_diff(d))


@app.command("deprecate")
def deprecate(spec: Annotated[str, typer.Argument(help="NAME@VERSION.")],
              reason: Annotated[str, typer.Option("--reason", help="Why it should no longer be used.")],
              registry: RegistryOption = None, as_json: JsonOption = False) -> None:
    """Mark a published version deprecated.

    Nothing is deleted; NAME@latest skips deprecated versions.
    """
    from priors.remote import open_registry

    rec = open_registry(registry).deprecate(spec, reason)
    _echo_json(rec.to_dict()) if as_json else typer.echo(f"{rec.spec} deprecated: {rec.deprecated}")


@app.command("mirror")
def mirror(to: Annotated[Path, typer.Option("--to", help="Folder to write the static mirror into.")],
           registry: RegistryOption = None, as_json: JsonOption = False) -> None:
    """Write a static copy of the registry that any web server can serve.

    Every artifact is verified first; the folder gets the registry layout plus index.json, so
    `--registry https://HOST/PATH` reads it (read-only). Run it again to refresh; nothing is deleted.
    """
    from priors.remote import open_registry
    from priors.remote import mirror as do_mirror

    d = do_mirror(open_registry(registry), to)
    if as_json:
        return _echo_json(d)
    typer.echo(f"{d['records']} records in {d['to']} ({d['copied']} artifacts copied); serve it, then use "
               "--registry https://HOST/PATH")


@app.command("import-smes")
def import_smes(file: Annotated[Path, typer.Argument(help="SMES v1.0 JSON (mean, basis, eigenv).")],
                name: Annotated[str, typer.Option("--name", help="Prior name.")],
                version: Annotated[str, typer.Option("--version", help="Semantic version.")],
                registry: RegistryOption = None, as_json: JsonOption = False) -> None:
    """Import a SportsCap SMES v1.0 JSON file.

    Publishes it to the registry and prints what the import assumes.
    """
    from priors.actions import import_smes as do_import

    rec, path, status, assumptions = do_import(file, name=name, version=version, registry=registry)
    if as_json:
        return _echo_json({**rec.to_dict(), "path": str(path), "status": status, "assumptions": assumptions})
    typer.echo(f"{rec.spec} {status}: {path}")
    typer.echo(f"assumed: {assumptions}")


@app.command("export-smes")
def export_smes(spec: SpecArg, out: Annotated[Path, typer.Option("--out", help="JSON file to write.")],
                space: Annotated[str, typer.Option("--space", help="Which space (default: general).")] = "general",
                registry: RegistryOption = None, as_json: JsonOption = False) -> None:
    """Export one space of a prior as SMES v1.0 JSON."""
    from priors.actions import export_smes as do_export

    path = do_export(spec, out, space=space, registry=registry)
    _echo_json({"spec": spec, "space": space, "path": str(path)}) if as_json else typer.echo(str(path))


@app.command("example-fits")
def example_fits(out: Annotated[Path, typer.Option("--out", help="Folder to write the simulated fits into.")],
                 athletes: Annotated[Optional[int], typer.Option("--athletes", help="Number of athletes (default: the library's 6).")] = None,
                 trials: Annotated[Optional[int], typer.Option("--trials", help="Trials per athlete (default: the library's 3).")] = None,
                 seed: Annotated[Optional[int], typer.Option("--seed", help="Random seed (default: the library's 0).")] = None,
                 as_json: JsonOption = False) -> None:
    """Write simulated fits to try the build.

    AMASS-style .npz fits with sub-motion annotations, for `priors build --fits`.
    """
    from core.options import given
    from priors.synthetic import write_example_fits

    paths = write_example_fits(out, **given(n_athletes=athletes, trials_per_athlete=trials, seed=seed))
    _echo_json({"out": str(out), "fits": len(paths)}) if as_json else typer.echo(f"{len(paths)} fits in {out}")


def register(root: typer.Typer, name: str) -> None:
    root.add_typer(app, name=name, help=HELP)
