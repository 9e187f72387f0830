"""Timestamps the project writes (catalog rows, registry records, artifacts): UTC, whole seconds, ISO 8601 "Z"."""
from __future__ import annotations

import datetime as _dt

__all__ = ["utc_now"]


def utc_now() -> str:
    """Now in UTC as "YYYY-MM-DDTHH:MM:SSZ"."""
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
