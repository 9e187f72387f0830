"""`sportscap body`: body models and marker layouts."""
from __future__ import annotations

import json

import typer

from commands._common import BodyModelOption, JsonOption, group

HELP = "Body models and marker layouts."
app = group(HELP)


@app.command("info")
def info(body_model: BodyModelOption = "default", as_json: JsonOption = False) -> None:
    """Summarize a body model (size, height, licence, digest)."""
    from body.loaders.summary import summarize_body_model

    s = summarize_body_model(body_model)
    if as_json:
        typer.echo(json.dumps(s.to_dict(), indent=2))
        return
    rows = [("model", s.model_id), ("source", s.source), ("layout", s.layout), ("vertices", s.vertices),
            ("faces", s.faces), ("joints", s.joints), ("betas", s.betas),
            ("height at beta=0", f"{s.height_m:.3f} m"), ("pose blend shapes", "yes" if s.pose_blend_shapes else "no"),
            ("licence", s.licence), ("digest", s.digest)]
    rows += [("dropped", d) for d in s.dropped]
    for key, value in rows:
        typer.echo(f"{key:<18} {value}")


def register(root: typer.Typer, name: str) -> None:
    from commands import body_layout  # the `layout` command lives beside, owned with body/markers/

    body_layout.register(app)
    root.add_typer(app, name=name, help=HELP)
