"""Marker-label vocabulary: subject prefixes, normalization and the vendor alias table.

Canonical labels are upper-case Plug-in Gait names (LASI, RBAK, ...) plus the CMU-only ones (LSHN, LMT5, ...)
and those of the full-body-57 set (HDTOP, LWRI, LKNEM, SACR, ...: body/markers/rules.py).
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
    # NexGen / older Vicon forearm spelling
    "LFRA": "LFRM", "RFRA": "RFRM",
    # Motion Analysis "R.TO" / "L.TO"; BTS "r should", "r knee", "r heel", "r met" (5th metatarsal)
    "LTO": "LTOE", "RTO": "RTOE", "LSHOULD": "LSHO", "RSHOULD": "RSHO", "LSHOULDER": "LSHO",
    "RSHOULDER": "RSHO", "LKNEE": "LKNE", "RKNEE": "RKNE", "LHEEL": "LHEE", "RHEEL": "RHEE",
    "LMET": "LMT5", "RMET": "RMT5", "LANKLE": "LANK", "RANKLE": "RANK", "LELBOW": "LELB", "RELBOW": "RELB",
    # Motion Analysis / Helen Hayes shank and thigh wands
    "LSHA": "LTIB", "RSHA": "RTIB",
    # Qualisys / ISB-style anatomical names (L_IAS, CV7, L_FLE, ...)
    "LIAS": "LASI", "RIAS": "RASI", "LIPS": "LPSI", "RIPS": "RPSI", "CV7": "C7", "TV10": "T10",
    "SXS": "STRN", "SJN": "CLAV", "SNJ": "CLAV", "LSAE": "LSHO", "RSAE": "RSHO", "LSAJ": "LSHO",
    "RSAJ": "RSHO", "LHLE": "LELB", "RHLE": "RELB", "LRSP": "LWRA", "RRSP": "RWRA", "LUSP": "LWRB",
    "RUSP": "RWRB", "LHM2": "LFIN", "RHM2": "RFIN", "LFLE": "LKNE", "RFLE": "RKNE", "LFAL": "LANK",
    "RFAL": "RANK", "LFCC": "LHEE", "RFCC": "RHEE", "LFM2": "LTOE", "RFM2": "RTOE", "LFM5": "LMT5",
    "RFM5": "RMT5",
    # Xsens MVN virtual markers (pLeftAcromion, ...)
    "PC7SPINALPROCESS": "C7", "PT10SPINALPROCESS": "T10", "PIJ": "CLAV", "PPX": "STRN",
    "PLEFTACROMION": "LSHO", "PRIGHTACROMION": "RSHO", "PLEFTARMLATEPICONDYLE": "LELB",
    "PRIGHTARMLATEPICONDYLE": "RELB", "PLEFTRADIALSTYLOID": "LWRA", "PRIGHTRADIALSTYLOID": "RWRA",
    "PLEFTULNARSTYLOID": "LWRB", "PRIGHTULNARSTYLOID": "RWRB", "PLEFTKNEELATEPICONDYLE": "LKNE",
    "PRIGHTKNEELATEPICONDYLE": "RKNE", "PLEFTLATMALLEOLUS": "LANK", "PRIGHTLATMALLEOLUS": "RANK",
    "PLEFTHEELFOOT": "LHEE", "PRIGHTHEELFOOT": "RHEE", "PLEFTFIFTHMETATARSAL": "LMT5",
    "PRIGHTFIFTHMETATARSAL": "RMT5",
    "PTOPOFHEAD": "HDTOP", "PBACKOFHEAD": "HDBACK", "PLEFTAURICULARIS": "LEAR", "PRIGHTAURICULARIS": "REAR",
    "PSACRUM": "SACR", "PLEFTARMMEDEPICONDYLE": "LELBM", "PRIGHTARMMEDEPICONDYLE": "RELBM",
    "PLEFTKNEEMEDEPICONDYLE": "LKNEM", "PRIGHTKNEEMEDEPICONDYLE": "RKNEM", "PLEFTMEDMALLEOLUS": "LANKM",
    "PRIGHTMEDMALLEOLUS": "RANKM", "PLEFTTOPOFHAND": "LFIN", "PRIGHTTOPOFHAND": "RFIN",
    # Motion Analysis Cortex / Helen Hayes full body: top, front and rear head, offset (asymmetry) marker on
    # the right scapula, sacral marker; medial copies are told apart by POINT:DESCRIPTIONS (-> RKNEM, ...)
    "THEA": "HDTOP", "FHEA": "HDFRONT", "RHEA": "HDBACK", "ROFF": "RBAK", "VSAC": "SACR",
    # Qualisys ISB-style names (QTM gait/full-body sets): head front/back left/right, ulna head, right
    # scapula, medial femoral epicondyle, medial malleolus, medial humeral epicondyle
    "LHDF": "LFHD", "RHDF": "RFHD", "LHDB": "LBHD", "RHDB": "RBHD", "LUHE": "LWRB", "RUHE": "RWRB",
    "RSCAP": "RBAK", "LFME": "LKNEM", "RFME": "RKNEM", "LTAM": "LANKM", "RTAM": "RANKM", "LHME": "LELBM",
    "RHME": "RELBM",
}
# Not aliases on purpose: CMU's LSHN (front of the shin) and Plug-in Gait's LTIB (lateral shank) are
# different markers; CMU's LMT5 has no Plug-in Gait twin. Both stay canonical labels of their own.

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
