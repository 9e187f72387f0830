"""`given(**kw)`: the options a command was given, so the library alone decides every default."""
from __future__ import annotations

from typing import Any

__all__ = ["given"]


def given(**kw: Any) -> dict[str, Any]:
    """The keyword arguments that are not None (a command's option left out is None: the library's default applies).

    Only None is dropped: 0, False, "" and () are values the user gave.
    """
    return {k: v for k, v in kw.items() if v is not None}
