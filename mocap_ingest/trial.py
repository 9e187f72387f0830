"""`Trial`: one subject's markers from one C3D file, validated and normalized (metres, seconds, Y up).

The first axis of every per-frame array is time (T frames); K labeled markers, G unlabeled points.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


def display_text(text: str) -> str:
    """`text` in a form that can be stored (HDF5, SQLite, JSON) and printed: unchanged when it is valid
    Unicode; otherwise (a path with Latin-1 bytes on a UTF-8 system reaches Python as surrogate escapes)
    the bytes that are not UTF-8 are shown as \\xNN: 'D\\xe9rrick.c3d'. Lossy on purpose: it names, it
    does not open."""
    try:
        text.encode("utf-8")
        return text
    except UnicodeEncodeError:
        pass
    try:
        return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
    except UnicodeEncodeError:  # lone surrogates that are not escaped bytes
        return text.encode("utf-8", "backslashreplace").decode("utf-8")


@dataclass(frozen=True)
class Event:
    """A C3D event. `frame` is relative to the trial's first frame (0 = first stored frame)."""

    label: str          # e.g. "Foot Strike", "somersault"
    context: str        # e.g. "Left", "General"; "" when the file has none
    frame: int          # index into the trial's arrays (rounded from time_s * rate_hz - first_frame)
    time_s: float       # seconds since the capture's frame 0, as stored (minutes * 60 + seconds)


@dataclass(frozen=True, eq=False)
class Trial:
    """Markers of one subject in one capture file.

    markers:    (T, K, 3) float64, metres, lab world Y up; NaN where missing.
    missing:    (T, K) bool: negative residual, NaN or all three coordinates exactly 0 in the file.
    residuals:  (T, K) float64, metres, as stored (negative where the file marks a sample invalid).
    unlabeled:  (T, G, 3) float64, metres, Y up: points left unlabeled (ghost candidates), NaN where missing.
    labels:     K canonical labels (prefix dropped, normalized, vendor alias resolved); raw_labels as found.
    model_outputs: name -> (T, 3) float64 as stored (Plug-in Gait angles, forces, ...), never used as markers.
    """

    source: str                       # path of the file read (or the store's content address)
    subject: str | None               # subject prefix ("Athlete01") or None
    rate_hz: float
    first_frame: int                  # the file's first frame number (header)
    labels: tuple[str, ...]
    raw_labels: tuple[str, ...]
    markers: np.ndarray
    missing: np.ndarray
    residuals: np.ndarray
    unlabeled: np.ndarray
    unlabeled_labels: tuple[str, ...]
    events: tuple[Event, ...] = ()
    model_outputs: dict[str, np.ndarray] = field(default_factory=dict)
    units_found: str = "m"            # POINT:UNITS as found ("mm", "cm", "m")
    up_axis_found: str = "Y"          # lab up axis as detected or overridden ("X", "Y", "Z", with sign: "+Z")
    conversions: tuple[str, ...] = () # what was converted, in words ("mm -> m", "Z-up -> Y-up")
    unknown_labels: tuple[str, ...] = ()  # canonical labels no known marker layout has
    warnings: tuple[str, ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)  # manufacturer, software, header facts, analog summary

    @property
    def num_frames(self) -> int:
        return int(self.markers.shape[0])

    @property
    def num_markers(self) -> int:
        return int(self.markers.shape[1])

    @property
    def times(self) -> np.ndarray:
        """(T,) float64 seconds since the first stored frame."""
        return np.arange(self.num_frames, dtype=np.float64) / self.rate_hz

    def marker_index(self, label: str) -> int:
        """Column of canonical `label` in `markers`; KeyError if absent."""
        return self.labels.index(label)
