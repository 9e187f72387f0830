"""Words and numbers as a person reads them: ordinals ("3rd"), plain values for tables (no Python reprs)."""
from __future__ import annotations

import math
from typing import Any

__all__ = ["count", "ordinal", "plain"]


def ordinal(n: int) -> str:
    """1st, 2nd, 3rd, 4th, 11th, 12th, 13th, 21st, 22nd, 101st, 111th."""
    n = int(n)
    suffix = "th" if n % 100 in (11, 12, 13) else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def count(n: int, word: str, plural: str | None = None) -> str:
    """'1 trial', '3 trials', '0 trials' ('1 body', '2 bodies' with plural='bodies')."""
    return f"{n} {word if n == 1 else (plural or word + 's')}"


def plain(value: Any, digits: int = 4) -> str:
    """A value for a human table: floats to `digits` significant digits (thousands with separators and no
    decimals), lists as 'a, b, c' ('none' when empty), dicts as 'k v, k v', None as '-', strings as they are."""
    if value is None or value == "":
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        return f"{value:,.0f}" if abs(value) >= 10 ** digits else f"{value:.{digits}g}"
    if isinstance(value, (list, tuple)):
        return ", ".join(plain(v, digits) for v in value) if value else "none"
    if isinstance(value, dict):
        return ", ".join(f"{k} {plain(v, digits)}" for k, v in value.items()) if value else "none"
    return str(value)
