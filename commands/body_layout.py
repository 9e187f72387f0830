"""`sportscap body layout`: write a marker layout derived for a body model (owned with body/markers/)."""
from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from commands._common import BodyModelOption


def register(app: typer.Typer) -> None:
    """Add the layout command(s) to the `body` group."""

    @app.command("layout")
    def layout(
        out: Annotated[Path, typer.Option("--out", help="Layout JSON file to write.")],
        body_model: BodyModelOption = "default",
        marker_set: Annotated[str, typer.Option("--marker-set", help="plug-in-gait-39 or cmu-41.")] = "plug-in-gait-39",
        offset_m: Annotated[Optional[float], typer.Option("--offset-m", help="Marker centre to skin, metres (default: the library's 9.5 mm, body.markers.layouts.DEFAULT_OFFSET_M).")] = None,
    ) -> None:
        """Place a standard marker set on a body model by anatomical rules and write the layout."""
        from body.markers import write_derived_layout
        from core.options import given

        lay = write_derived_layout(body_model, marker_set, out, **given(offset_m=offset_m))
        typer.echo(f"wrote {out}: {len(lay)} markers ({lay.name}) on {lay.model_id} (digest {lay.model_digest[:12]})")
