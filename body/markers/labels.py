"""Marker-label vocabulary: subject prefixes, normalization and the vendor alias table.

Canonical labels are upper-case Plug-in Gait names (LASI, RBAK, ...) plus the CMU-only ones (LSHN, LMT5, ...).
Ingest maps every raw C3D label through `canonical_label`; layouts are keyed by canonical labels.
"""
from __future__ import annotations

import re

# Vendor spelling (already normalized: upper case, no spaces/dots/underscores/hyphens) -> canonical label.
ALIASES: dict[str, str] = {
    # CMU / MoSh waist markers vs Plug-in Gait pelvis markers
    "LFWT": "LASI", "RFWT": "RASI", "LBWT": "LPSI", "RBWT": "RPSI",
    # CMU back marker
    "RBAC": "RBAK",
    # Codamotion "L.ASIS", BTS "r asis", Xsens "pLeftASI"
    "LASIS": "LASI", "RASIS": "RASI", "LPSIS": "LPSI", "RPSIS": "RPSI",
    "PLEFTASI": "LASI", "PRIGHTASI": "RASI", "PLEFTPSI": "LPSI", "PRIGHTPSI": "RPSI",
}

_UNLABELED = re.compile(r"^(\*\d+|MARKER\d+|UNLABELED\d*|UNNAMED\d*|M\d{3,})$")
_STRIP = re.compile(r"[\s._\-]+")


def split_subject(raw: str) -> tuple[str | None, str]:
    """Split a C3D label into (subject prefix or None, label): 'Athlete01:LASI' -> ('Athlete01', 'LASI')."""
    text = raw.strip()
    if ":" in text:
        subject, _, label = text.rpartition(":")
        subject = subject.strip()
        return (subject or None), label.strip()
    return None, text


def normalize_label(label: str) -> str:
    """Upper case with spaces, dots, underscores and hyphens removed: ' l.asi ' -> 'LASI'."""
    return _STRIP.sub("", label).upper()


def is_unlabeled(label: str) -> bool:
    """True for points the capture software left unlabeled ('*12', 'Marker_3', ''): ghost candidates."""
    norm = normalize_label(label)
    return norm == "" or bool(_UNLABELED.match(norm))


def canonical_label(raw: str) -> str:
    """The canonical label for a raw C3D label: prefix dropped, normalized, vendor alias resolved.

    Unknown labels come back normalized (not None), so callers can report them by name.
    """
    _, label = split_subject(raw)
    norm = normalize_label(label)
    return ALIASES.get(norm, norm)
