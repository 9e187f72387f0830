"""One module per command group; `REGISTRY` lists them in the order `sportscap --help` shows them.

Each module exposes `register(root_app, name)`, which adds either a sub-app (a group of commands) or a
single command to the root. Modules import their library lazily inside each command.
"""
from __future__ import annotations

from commands import body, demo, ingest, session, simulate, fit, priors, report, capture, train, infer
from commands import parse

REGISTRY = [
    ("demo", demo.register),
    ("ingest", ingest.register),
    ("session", session.register),
    ("simulate", simulate.register),
    ("fit", fit.register),
    ("priors", priors.register),
    ("report", report.register),
    ("capture", capture.register),
    ("train", train.register),
    ("infer", infer.register),
    ("body", body.register),
    ("parse", parse.register),
]

__all__ = ["REGISTRY"]
