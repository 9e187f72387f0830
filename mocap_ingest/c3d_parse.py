"""Parse a C3D with ezc3d into plain, picklable arrays and Python values, nothing interpreted.

The risky step of reading a C3D: ezc3d can crash, hang or allocate without bound on damaged files, so
`safe_read` runs `parse_c3d` in a capped child process; `c3d_read.trials_from_parsed` interprets the result.
Text is decoded here, once (`decode_text`): every later step sees valid Unicode.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from mocap_ingest.c3d_header import read_header
from mocap_ingest.trial import display_text

__all__ = ["decode_text", "parse_c3d"]


def decode_text(text: str) -> tuple[str, bool]:
    """C3D text by the reader's one rule: UTF-8, else Latin-1. Returns (text, True when read as Latin-1).

    ezc3d hands over bytes that are not UTF-8 as surrogate escapes ('D\\udce9rrick'); those strings are
    turned back into their bytes and decoded as Latin-1 (every byte is a Latin-1 character: 'Dérrick').
    """
    try:
        text.encode("utf-8")
        return text, False
    except UnicodeEncodeError:
        pass
    try:
        return text.encode("utf-8", "surrogateescape").decode("latin-1"), True
    except UnicodeEncodeError:  # a lone surrogate that is not an escaped byte
        return display_text(text), True


def _param_value(value: Any, where: str, latin1: set[str]) -> Any:
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, (list, tuple, str)):
        out = []
        for v in ([value] if isinstance(value, str) else value):
            text, was = decode_text(str(v))
            if was:
                latin1.add(where)
            out.append(text)
        return out[0] if isinstance(value, str) else out
    return value


def _name(text: str, latin1: set[str]) -> str:
    out, was = decode_text(str(text))
    if was:
        latin1.add(f"name {out}")
    return out


def parse_c3d(path: str | Path) -> dict[str, Any]:
    """Read a C3D with ezc3d into plain arrays (run this in a child process for untrusted files).

    Returns points (3, K, T) float64 in file units with NaN where ezc3d marks a sample invalid,
    residuals (K, T) float64 file units, labels (all POINT:LABELS, LABELS2, ... entries), params
    {group: {name: value}}, header facts (0-based first/last frame, rate), analog summary, the raw
    header's frame count (ezc3d quietly shrinks its own on truncated files).
    """
    import ezc3d

    path = Path(path)
    header = read_header(path)
    try:
        str(path).encode("utf-8")
        c = ezc3d.c3d(str(path), extract_forceplat_data=False)
    except UnicodeEncodeError:  # ezc3d takes UTF-8 names only: open a non-UTF-8 name through a link
        import tempfile

        with tempfile.TemporaryDirectory(prefix="sportscap-c3d.") as tmp:
            link = Path(tmp) / "file.c3d"
            os.symlink(path.resolve(), link)
            c = ezc3d.c3d(str(link), extract_forceplat_data=False)
    params: dict[str, dict[str, Any]] = {}
    latin1: set[str] = set()  # where text was not UTF-8 (decoded once, here: every later step sees str)
    for gname, group in c["parameters"].items():
        g = _name(gname, latin1)
        params[g] = {_name(p, latin1): _param_value(v.get("value"), f"{g}:{_name(p, latin1)}", latin1)
                     for p, v in group.items() if p != "__METADATA__" and isinstance(v, dict)}
    point = params.get("POINT", {})
    labels: list[str] = list(point.get("LABELS", []) or [])
    i = 2
    while f"LABELS{i}" in point:
        labels += list(point[f"LABELS{i}"] or [])
        i += 1
    pts = np.asarray(c["data"]["points"], dtype=np.float64)
    res = c["data"]["meta_points"].get("residuals")
    res = np.asarray(res, dtype=np.float64)[0] if res is not None and np.size(res) else np.zeros(pts.shape[1:])
    analogs = c["data"]["analogs"]
    analog_rate = np.asarray(params.get("ANALOG", {}).get("RATE", [0.0]), dtype=np.float64).ravel()
    hp = c["header"]["points"]
    hev = c["header"].get("events", {}) or {}
    return {
        "points": pts[:3] if pts.ndim == 3 and pts.shape[0] >= 3 else np.zeros((3, 0, 0)),
        "residuals": res,
        "labels": labels,
        "params": params,
        "first_frame": int(hp.get("first_frame", 0)),
        "header_rate": float(hp.get("frame_rate", 0.0)),
        "header_frames": header.num_frames,
        "header": header,
        "header_events": {"times": list(hev.get("events_time", ()) or ()),
                          "labels": _param_value(list(hev.get("events_label", ()) or ()), "header events", latin1)},
        # analog channels stay in the raw bytes (the store keeps them); the trial records what there is
        "analog": {"channels": int(analogs.shape[1]) if analogs.ndim == 3 else 0,
                   "samples": int(analogs.shape[2]) if analogs.ndim == 3 else 0,  # all frames, per channel
                   "rate_hz": float(analog_rate[0]) if analog_rate.size else 0.0,
                   "labels": list(params.get("ANALOG", {}).get("LABELS", []) or [])[:2000]},
        "has_rotations": "ROTATION" in params,
        "text_latin1": sorted(latin1),
    }
