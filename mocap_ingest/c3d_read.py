"""Read C3D files into `Trial`s (metres, Y up, NaN + mask for missing), one per subject.

Three modules, so that the risky step can run in a child process (see `safe_read`):
0. `c3d_header.read_header(path) -> C3DHeader`: the 512-byte header, standard library only (pre-checks).
1. `c3d_parse.parse_c3d(path) -> dict`: ezc3d reads the file; the result is plain numpy arrays and Python
   values (picklable), nothing interpreted. ezc3d can crash, hang or allocate without bound on damaged files.
2. `trials_from_parsed(parsed, ...) -> list[Trial]` (here): pure numpy; labels, subjects, units, up axis,
   missing samples, model outputs, events; refuses files with nothing usable (`C3DFormatError`).

`read_trials(path)` (here) does both, by default through the safe child-process reader.

Conventions found in real files and how they are handled:
- first frame: the C3D header stores it 1-based; ezc3d and `Trial.first_frame` are 0-based, so stored
  frame i was captured at time (first_frame + i) / rate. Vicon event times follow the same clock, so
  an event at time t sits at index round(t * rate) - first_frame (checked against the Vicon files).
- EVENT:TIMES is (2, N): minutes and seconds; the time is minutes * 60 + seconds.
- Event names: EVENT:LABELS, or EVENT:CONTEXTS when LABELS is empty (Motion Analysis Cortex).
- Text: decoded once, in `c3d_parse`: UTF-8, else Latin-1 (`decode_text`); the trial's conversions name
  the parameters that were Latin-1. Nothing later sees a string that is not valid Unicode.
- Duplicated labels: a copy that never carries data is dropped (warning). Copies of a known layout label
  that POINT:DESCRIPTIONS tells apart (Cortex "R.Knee" / "R.Knee.Medial") get distinct labels (RKNE,
  RKNEM); other copies that carry data are refused with a label-map recipe (a fit cannot tell which one
  is the marker); copies of other labels (virtual points) are kept, the later ones renamed 'LABEL#2', ...
- Plausibility (damaged files used to be accepted with 1e9 Hz rates and 1,700 m athletes): rates, the
  frame layout and range, the markers' size, wild samples and body height are checked in
  `trials_from_parsed`; each decision is in the trial's conversions, warnings start with SUSPECT.
"""
from __future__ import annotations

import logging
import re
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from body.markers import known_labels
from body.markers import labels as _labels
from mocap_ingest.axes import UNIT_TO_M, detect_up_axis, lab_to_y_up, parse_axis
from mocap_ingest.c3d_parse import parse_c3d
from mocap_ingest.errors import C3DFormatError
from mocap_ingest.safe_read import precheck, safe_parse
from mocap_ingest.trial import Event, Trial

__all__ = ["trials_from_parsed", "read_trials", "read_trial", "known_labels"]

log = logging.getLogger(__name__)

MODEL_OUTPUT_GROUPS = ("ANGLES", "FORCES", "MOMENTS", "POWERS", "MODELED_MARKERS", "REACTIONS")
# Plug-in Gait / CGM output names (when the file does not list them in POINT:ANGLES etc.).
_MODEL_NAME = re.compile(r"(Angles?|Forces?|Moments?|Powers?|NormalisedGRF|CentreOfMass\w*|GroundReaction\w*)$")
# Plug-in Gait / CGM bone points: segment name + Origin/Anterior/Lateral/Proximal (PELO, LFEA, PELVISCGM24O);
# a model output only when all four of a segment exist (LCLA alone is a clavicle marker in some sets).
_BONE = re.compile(r"^(\w{3,})([OALP])$")


def _labels_parts(labels: list[str]) -> tuple[str, ...]:
    from body.markers.rules import unconstrained_parts

    return unconstrained_parts(labels)


def _first(params: dict, group: str, name: str, default: Any = None) -> Any:
    v = params.get(group, {}).get(name)
    if v is None:
        return default
    if isinstance(v, np.ndarray):
        return v.ravel()[0] if v.size else default
    if isinstance(v, list):
        return v[0] if v else default
    return v


def _str_list(params: dict, group: str, name: str) -> list[str]:
    v = params.get(group, {}).get(name)
    if v is None:
        return []
    if isinstance(v, np.ndarray):
        return [str(x) for x in v.ravel()]
    return [str(x).strip() for x in v]


def _model_output_mask(raw: list[str], params: dict) -> np.ndarray:
    """(K,) bool: points that are model outputs (listed in POINT:ANGLES etc., PiG output names, bone quartets)."""
    listed = set()
    for g in MODEL_OUTPUT_GROUPS:
        listed.update(x.strip() for x in _str_list(params, "POINT", g))
    split = [_labels.split_subject(x) for x in raw]
    norm = [_labels.normalize_label(n) for _, n in split]
    quartets: dict[tuple[str | None, str], set[str]] = {}
    for (subj, _), n in zip(split, norm):
        m = _BONE.match(n)
        if m:
            quartets.setdefault((subj, m.group(1)), set()).add(m.group(2))
    out = np.zeros(len(raw), dtype=bool)
    for i, (x, (subj, name), n) in enumerate(zip(raw, split, norm)):
        m = _BONE.match(n)
        bone = bool(m) and quartets.get((subj, m.group(1))) == set("OALP")
        out[i] = x.strip() in listed or name in listed or bool(_MODEL_NAME.search(name)) or bone
    return out


def _events(params: dict, parsed: dict, rate: float, first: int, T: int, subject: str | None,
            n_subjects: int) -> tuple[list[Event], list[str]]:
    warnings: list[str] = []
    ev = params.get("EVENT", {})
    times = ev.get("TIMES")
    labels = _str_list(params, "EVENT", "LABELS")
    contexts = _str_list(params, "EVENT", "CONTEXTS")
    subjects = _str_list(params, "EVENT", "SUBJECTS")
    secs: list[float] = []
    if isinstance(times, np.ndarray) and times.size:
        t = np.asarray(times, dtype=np.float64)
        t = t.reshape(2, -1) if t.ndim == 1 and t.size % 2 == 0 else t
        if t.ndim == 2 and t.shape[0] == 2:
            secs = list(t[0] * 60.0 + t[1])
        used = _first(params, "EVENT", "USED", len(secs))
        try:
            secs = secs[: max(int(used), 0)]
        except (TypeError, ValueError):
            pass
    elif parsed.get("header_events", {}).get("times"):
        hl = parsed["header_events"]["labels"]
        pairs = [(float(tm), lb) for tm, lb in zip(parsed["header_events"]["times"], hl) if lb.strip()]
        secs = [p[0] for p in pairs]
        labels = [p[1] for p in pairs]
        contexts = []
    out = []
    for i, s in enumerate(secs):
        lab = labels[i].strip() if i < len(labels) else ""
        ctx = contexts[i].strip() if i < len(contexts) else ""
        if not lab and ctx:  # Motion Analysis Cortex leaves LABELS empty, the name sits in CONTEXTS
            lab, ctx = ctx, ""
        who = subjects[i].strip() if i < len(subjects) else ""
        if n_subjects > 1 and who and subject and who != subject:
            continue
        if not np.isfinite(s):
            warnings.append(f"event {lab!r} has no valid time, dropped")
            continue
        frame = int(round(s * rate)) - first
        if not 0 <= frame < T:
            warnings.append(f"event {lab or '?'!r} at {s:.3f} s lies outside the stored frames, dropped")
            continue
        out.append(Event(label=lab, context=ctx, frame=frame, time_s=float(s)))
    out.sort(key=lambda e: (e.frame, e.label))
    return out, warnings


def _units(params: dict, pts: np.ndarray, warnings: list[str]) -> tuple[str, float]:
    raw = str(_first(params, "POINT", "UNITS", "") or "").strip()
    key = raw.lower()
    if key in UNIT_TO_M:
        return raw, UNIT_TO_M[key]
    ok = np.isfinite(pts)
    with np.errstate(invalid="ignore", over="ignore"):  # the median: a few damaged samples do not decide
        ok &= pts != 0  # missing samples are often written as zeros
        span = float(np.median(np.abs(pts[ok]))) if ok.any() else 0.0
    guess = "mm" if span > 50 else "m"
    warnings.append(f"POINT:UNITS {raw!r} not understood; assumed {guess} from the data range")
    return raw or guess, UNIT_TO_M[guess]


def apply_label_map(split: list[tuple[str | None, str]], label_map: dict[str, str] | None
                    ) -> tuple[list[str | None], list[str]]:
    """The canonical label a label map gives each point (None: not mapped) and the entries applied.

    Keys match the label without its subject prefix, normalized ('R.KNE_M' matches 'RKNE_M'); 'RKNE#2' is
    the 2nd point of one subject labeled RKNE (file order); 'Derrick:RKNE' applies to one subject only.
    The value goes through the alias table like any raw label.
    """
    if not label_map:
        return [None] * len(split), []
    entries: dict[tuple[str | None, str, int | None], tuple[str, str]] = {}
    for key, value in label_map.items():
        subj, name = _labels.split_subject(key)
        base, _, nth = name.partition("#")
        entries[(subj, _labels.normalize_label(base), int(nth) if nth.isdigit() else None)] = (key, value)
    seen: dict[tuple[str | None, str], int] = {}
    out: list[str | None] = []
    applied: list[str] = []
    for subj, name in split:
        norm = _labels.normalize_label(name)
        n = seen[(subj, norm)] = seen.get((subj, norm), 0) + 1
        hit = next((entries[k] for k in ((subj, norm, n), (None, norm, n), (subj, norm, None), (None, norm, None))
                    if k in entries), None)
        out.append(_labels.canonical_label(hit[1]) if hit else None)
        if hit and f"{hit[0]} -> {hit[1]}" not in applied:
            applied.append(f"{hit[0]} -> {hit[1]}")
    return out, applied


def _qualifier(description: str) -> str | None:
    """'M' for a copy POINT:DESCRIPTIONS calls medial, '' for lateral, None when it says neither."""
    words = set(re.findall(r"[a-z]+", description.lower()))
    if words & {"medial", "med"}:
        return "M"
    if words & {"lateral", "lat"}:
        return ""
    return None


def _resolve_duplicates(canon: list[str], keep: np.ndarray, has_data: np.ndarray, known: frozenset[str],
                        path: str, *, descriptions: list[str] | None = None, keys: list[str] | None = None
                        ) -> tuple[list[str], np.ndarray, list[str]]:
    """Drop empty copies; copies of a known label that POINT:DESCRIPTIONS tells apart (medial / lateral)
    get distinct labels (RKNE + 'Medial' -> RKNEM); other conflicting copies of known labels are refused
    with a label-map recipe; copies of other labels are renamed LABEL#2, .... Works on one subject.
    keys: each point's label-map key ('RKNE#2'), for the recipe."""
    warnings: list[str] = []
    canon = list(canon)
    keep = keep.copy()
    descriptions = descriptions or [""] * len(canon)
    seen: dict[str, list[int]] = {}
    for i, c in enumerate(canon):
        if keep[i]:
            seen.setdefault(c, []).append(i)
    dropped, renamed, refused, told = [], [], [], []
    for c, idx in seen.items():
        if len(idx) < 2:
            continue
        live = [i for i in idx if has_data[i]]
        for i in idx:
            if not has_data[i] and (live or i != idx[0]):
                keep[i] = False
                dropped.append(c)
        live = live or [idx[0]]
        if len(live) > 1:
            if c in known:
                quals = [_qualifier(descriptions[i]) for i in live]
                names = [c + (q or "") for q in quals]
                if len(set(names)) == len(names) and not (set(names) - {c}) & set(canon):
                    for i, n in zip(live, names):
                        if n != c:
                            canon[i] = n
                            told.append(f"{c} -> {n}")
                    continue
                refused.append((c, keys[live[1]] if keys else f"{c}#2"))
                continue
            for n, i in enumerate(live[1:], start=2):
                canon[i] = f"{c}#{n}"
                renamed.append(c)
    if refused:
        c, key = refused[0]
        raise C3DFormatError(f"duplicated labels {', '.join(sorted({r[0] for r in refused}))} (several copies carry "
                             "data and POINT:DESCRIPTIONS does not tell them apart)", path=path,
                             hint=f"name the copies with a label map: sportscap ingest --label-map '{key}={c}M' ... "
                                  f"or in session.toml [labels] \"{key}\" = \"{c}M\"")
    if dropped:
        warnings.append(f"duplicated labels {', '.join(sorted(set(dropped)))}: empty copies dropped")
    if told:
        warnings.append(f"duplicated labels: copies POINT:DESCRIPTIONS calls medial renamed {', '.join(told)}")
    if renamed:
        warnings.append(f"duplicated labels {', '.join(sorted(set(renamed)))}: later copies renamed LABEL#2, ...")
    return canon, keep, warnings


# Plausibility limits (issue: damaged files were accepted with 1e9 Hz rates and 1,700 m athletes).
PLAUSIBLE_RATE_HZ = (0.5, 100_000.0)
RATE_AGREE = 1e-4           # relative: two rates agree (float32 rounding), 240 vs 241 Hz do not
MAX_SPAN_M = 100.0          # a typical frame's markers never span more than this (a lab is smaller)
MAX_FROM_OTHERS_M = 100.0   # a sample this far from its frame's median point is damaged data
MAX_FROM_ORIGIN_M = 10_000.0
MAX_BODY_HEIGHT_M = 3.0
SUSPECT = "suspect data: "  # prefix of the warnings these checks give (ingest prints them naming the file)


def _rate_ok(r: float) -> bool:
    return bool(np.isfinite(r)) and PLAUSIBLE_RATE_HZ[0] <= r <= PLAUSIBLE_RATE_HZ[1]


def _frame_rate(params: dict, parsed: dict, src: str, warnings: list[str], conversions: list[str]) -> float:
    """The point rate: POINT:RATE and the header's rate checked against each other.

    Agreeing (RATE_AGREE): POINT:RATE. One of them not a frame rate (outside 0.5 Hz..100 kHz, NaN): the other,
    with a warning. Both plausible but different: the one TRIAL:CAMERA_RATE or ANALOG:RATE / analog
    samples per frame confirms, with a warning; refused when nothing decides.
    """
    # the header's own bytes (ezc3d's header rate already follows POINT:RATE)
    header = float(getattr(parsed.get("header"), "rate_hz", parsed.get("header_rate", 0.0)) or 0.0)
    value = _first(params, "POINT", "RATE", None)
    try:
        point = float(value) if value is not None else float("nan")
    except (TypeError, ValueError):
        point = float("nan")
    if value is None and _rate_ok(header):
        return header
    if _rate_ok(point) and _rate_ok(header) and abs(point - header) <= RATE_AGREE * max(point, header):
        return point
    if not _rate_ok(point) and not _rate_ok(header):
        raise C3DFormatError(f"POINT:RATE is {point:g} and the header's rate {header:g} Hz", path=src,
                             hint="the frame rate must be > 0")
    if _rate_ok(point) != _rate_ok(header):
        used, bad = (point, f"the header's rate {header:g} Hz") if _rate_ok(point) else (header, f"POINT:RATE {point:g} Hz")
        why = f"{bad} is not a frame rate; used {'POINT:RATE' if used == point else 'the header'}'s {used:g} Hz"
        warnings.append(SUSPECT + why)
        conversions.append(f"frame rate: {why}")
        return used
    evidence = []
    cam = _first(params, "TRIAL", "CAMERA_RATE", None)
    if cam is not None:
        evidence.append(("TRIAL:CAMERA_RATE", float(cam)))
    header_obj = parsed.get("header")
    a_rate = float(_first(params, "ANALOG", "RATE", 0.0) or 0.0)
    a_used = int(_first(params, "ANALOG", "USED", 0) or 0)
    per_frame = int(getattr(header_obj, "analog_per_frame", 0) or 0)
    if a_rate > 0 and a_used > 0 and per_frame > 0 and per_frame % a_used == 0:
        evidence.append(("ANALOG:RATE / analog samples per frame", a_rate / (per_frame // a_used)))
    for cand in (point, header):
        said = [name for name, e in evidence if np.isfinite(e) and abs(e - cand) <= RATE_AGREE * cand]
        other = header if cand == point else point
        if said and not any(np.isfinite(e) and abs(e - other) <= RATE_AGREE * other for _, e in evidence):
            why = (f"POINT:RATE {point:g} Hz and the header's {header:g} Hz disagree; used {cand:g} Hz "
                   f"({said[0]} says so)")
            warnings.append(SUSPECT + why)
            conversions.append(f"frame rate: {why}")
            return cand
    raise C3DFormatError(f"frame rate: POINT:RATE says {point:g} Hz, the header {header:g} Hz, and nothing in the "
                         "file tells which is right", path=src, hint="damaged file? export it again from the capture software")


def _frame_range(params: dict, parsed: dict, T: int, src: str, warnings: list[str], conversions: list[str]) -> None:
    """Check the header's frame range against POINT:FRAMES and TRIAL:ACTUAL_START_FIELD.

    A header whose frame count POINT:FRAMES contradicts while the file holds POINT:FRAMES frames is
    damaged (its first or last frame was changed: the data read would be cut and shifted): refused.
    Other disagreements keep the header (it is what the data were read with) and warn.
    """
    header = parsed.get("header")
    first = int(parsed.get("first_frame", 0))
    count = int(parsed.get("header_frames", T))
    frames = _first(params, "POINT", "FRAMES", None)
    if frames is not None and count < 65534 and T >= count:  # (a short file is reported as truncated)
        try:
            pf = int(float(frames)) % 65536  # int16 in some writers: > 32767 reads negative
        except (TypeError, ValueError, OverflowError):
            pf = None
        if pf is not None and pf != count:
            size = getattr(header, "size", 0)
            fb = (4 * getattr(header, "num_points", 0) + getattr(header, "analog_per_frame", 0)) * \
                (4 if getattr(header, "is_float", True) else 2)
            held = (size - (getattr(header, "data_block", 1) - 1) * 512) // fb if fb > 0 else 0
            if pf > count and held >= pf:
                raise C3DFormatError(f"damaged header: it says {count} frames (frames {first + 1}..{first + count}) "
                                     f"but POINT:FRAMES and the data hold {pf}", path=src,
                                     hint="export the file again from the capture software")
            why = f"POINT:FRAMES says {pf} frames, the header {count}; kept the header's {count}"
            warnings.append(SUSPECT + why)
            conversions.append(f"frames: {why}")
    start = params.get("TRIAL", {}).get("ACTUAL_START_FIELD")
    if isinstance(start, np.ndarray) and start.size >= 1 and count < 65534:
        s = start.ravel().astype(np.int64)
        t_first = int(s[0] % 65536) + (65536 * int(s[1] % 65536) if s.size >= 2 else 0) - 1
        if t_first != first:
            why = (f"first frame: the header says {first + 1}, TRIAL:ACTUAL_START_FIELD {t_first + 1}; "
                   f"used the header's")
            warnings.append(SUSPECT + why)
            conversions.append(why)


def _frame_layout(params: dict, parsed: dict, K: int, T: int, src: str, warnings: list[str],
                  conversions: list[str]) -> None:
    """Check that the frames ezc3d read fit the data section. ezc3d lays a frame out as K points plus
    channels x (ANALOG:RATE / POINT:RATE) analog samples, so a damaged POINT:RATE, ANALOG:RATE or POINT:USED
    reads every frame from the wrong bytes (measured: POINT:RATE 1e9 on a file with analog data). Refused
    when that layout disagrees with the header's and does not fill the data section; bytes left over for
    whole frames beyond the header's count are a warning."""
    header = parsed.get("header")
    if header is None or not getattr(header, "size", 0) or T == 0:
        return
    analog = parsed.get("analog", {})
    channels, samples = int(analog.get("channels", 0)), int(analog.get("samples", 0))
    per_frame = channels * (samples // T) if channels else 0
    word = 4 if header.is_float else 2
    frame_bytes = (4 * K + per_frame) * word
    extra = header.size - (header.data_block - 1) * 512 - T * frame_bytes
    if per_frame != header.analog_per_frame and not 0 <= extra <= 512:
        rates = f"ANALOG:RATE {_first(params, 'ANALOG', 'RATE', '?')} Hz / POINT:RATE {_first(params, 'POINT', 'RATE', '?')} Hz"
        raise C3DFormatError(f"damaged file: frames read with {per_frame} analog samples each ({rates}), the header "
                             f"says {header.analog_per_frame}, and {T} such frames do not fit the data section",
                             path=src, hint="export the file again from the capture software")
    if extra >= 512 + frame_bytes:
        why = (f"the file holds {extra // frame_bytes} more frames of data than its header's {T} frames; "
               "kept the header's")
        warnings.append(SUSPECT + why)
        conversions.append(f"frames: {why}")


def _typical_span(points: np.ndarray) -> float:
    """Median over frames (with >= 2 valid points) of the largest side of the box holding the middle 80 %
    of the valid points (10th to 90th percentile per axis)."""
    ok = np.isfinite(points).all(axis=2)
    enough = ok.sum(axis=1) >= 2
    if not enough.any():
        return 0.0
    import warnings as _w

    p = np.where(ok[..., None], points, np.nan)[enough]
    with np.errstate(invalid="ignore", over="ignore"), _w.catch_warnings():
        _w.simplefilter("ignore", RuntimeWarning)
        lo, hi = np.nanpercentile(p, [10, 90], axis=1)  # (F, 3) each: a few wild samples do not decide
        side = hi - lo
    side = np.where(np.isfinite(side), side, np.inf)
    return float(np.median(side.max(axis=1)))


def _body_height(points: np.ndarray) -> float:
    """Median over frames (with >= 2 valid markers) of the vertical (Y) extent of the valid markers."""
    y = points[..., 1]
    ok = np.isfinite(y)
    enough = ok.sum(axis=1) >= 2
    if not enough.any():
        return 0.0
    yy = np.where(ok, y, np.nan)[enough]
    with np.errstate(invalid="ignore", over="ignore"):
        ext = np.nanmax(yy, axis=1) - np.nanmin(yy, axis=1)
    return float(np.median(np.where(np.isfinite(ext), ext, np.inf)))


def _scale_hint(units: str, span: float) -> str:
    """The fix to suggest for a file `span` metres wide under POINT:UNITS `units`."""
    declared = UNIT_TO_M.get(units.strip().lower())
    if declared:
        for unit in ("mm", "cm", "m"):
            alt = span / declared * UNIT_TO_M[unit]
            if unit != units.strip().lower() and 0.3 <= alt <= 5.0:
                return f"in {unit} it would be {alt:.2f} m: is POINT:UNITS {units!r} wrong? Fix it and export again"
    return "damaged POINT:UNITS or POINT:SCALE? Export the file again from the capture software"


def _check_size(lab_m: np.ndarray, use: np.ndarray, units: str, src: str) -> float:
    """Refuse a file whose markers span more than MAX_SPAN_M in a typical frame (units or scale damage)."""
    span = _typical_span(lab_m[:, use])
    if not span <= MAX_SPAN_M:
        raise C3DFormatError(f"implausible size: the markers span {span:,.4g} m in a typical frame "
                             f"(POINT:UNITS {units!r})", path=src, hint=_scale_hint(units, span))
    return span


def _far_samples(lab_m: np.ndarray, use: np.ndarray) -> np.ndarray:
    """(T, K) bool: valid samples of the `use` points farther than MAX_FROM_OTHERS_M from their frame's
    median point, or than MAX_FROM_ORIGIN_M from the origin (bit flips in the data: 7e6..6e34 m)."""
    import warnings as _w

    out = np.zeros(lab_m.shape[:2], dtype=bool)
    pts = lab_m[:, use]
    ok = np.isfinite(pts).all(axis=2)
    if not ok.any():
        return out
    with np.errstate(invalid="ignore", over="ignore"), _w.catch_warnings():
        _w.simplefilter("ignore", RuntimeWarning)  # all-NaN frames
        med = np.nanmedian(pts, axis=1, keepdims=True)
        d = np.linalg.norm(pts - med, axis=2)
        far = ok & (~(d <= MAX_FROM_OTHERS_M) | ~(np.abs(pts) <= MAX_FROM_ORIGIN_M).all(axis=2))
    out[:, use] = far
    return out


def trials_from_parsed(parsed: dict[str, Any], source: str | Path, *, up_axis: str | None = None,
                       known: frozenset[str] | None = None, allow_truncated: bool = False,
                       label_map: dict[str, str] | None = None) -> list[Trial]:
    """Interpret `parse_c3d` output: one Trial per subject prefix. C3DFormatError when nothing is usable.

    up_axis: the lab's up axis ('+Z', 'Y', ...) to override detection; None detects it from the data.
    allow_truncated: keep the frames a short file holds (with a warning) instead of refusing it.
    label_map: raw label -> label ('RKNE_M' -> 'RKNEM'; 'RKNE#2' names the 2nd point labeled RKNE,
    'Derrick:RKNE' one subject's), applied before the alias table (`label_map.parse_label_map`).
    Plausibility: the frame rate, the frame range, the markers' size, isolated wild samples and each
    body's height are checked (see the PLAUSIBLE_*/MAX_* limits); each decision is in `conversions`.
    """
    src = str(source)
    params = parsed["params"]
    pts = np.asarray(parsed["points"], dtype=np.float64)  # (3, K, T) file units
    K, T = pts.shape[1], pts.shape[2]
    if K == 0:
        extra = " (segment poses in a ROTATION group)" if parsed.get("has_rotations") else ""
        raise C3DFormatError(f"no points (markerless export){extra}", path=src)
    expected = int(parsed.get("header_frames", T))
    end = params.get("TRIAL", {}).get("ACTUAL_END_FIELD")
    if expected >= 65534 and isinstance(end, np.ndarray) and end.size >= 2:  # header field clipped
        start = params["TRIAL"].get("ACTUAL_START_FIELD", np.array([1, 0]))
        expected = int(end.ravel()[0]) + 65536 * int(end.ravel()[1]) - int(start.ravel()[0]) + 1
    warnings: list[str] = []
    if T < expected:
        if not allow_truncated or T == 0:
            raise C3DFormatError(f"truncated: header says {expected} frames, data has {T}", path=src)
        warnings.append(f"truncated: header says {expected} frames, data has {T}; kept the {T}")
    if T == 0:
        raise C3DFormatError("zero frames", path=src)
    conversions: list[str] = []
    if parsed.get("text_latin1"):
        conversions.append("text not UTF-8, read as Latin-1: " + ", ".join(parsed["text_latin1"]))
    _frame_range(params, parsed, T, src, warnings, conversions)
    rate = _frame_rate(params, parsed, src, warnings, conversions)
    if not warnings or not warnings[0].startswith("truncated"):
        _frame_layout(params, parsed, K, T, src, warnings, conversions)
    raw = [str(x) for x in parsed["labels"]][:K]
    if len(parsed["labels"]) != K:
        warnings.append(f"POINT:LABELS has {len(parsed['labels'])} entries for {K} points")
    raw += [""] * (K - len(raw))
    res = np.asarray(parsed["residuals"], dtype=np.float64)
    if res.shape != (K, T):
        res = np.zeros((K, T))
    xyz = pts.transpose(2, 1, 0)  # (T, K, 3)
    missing = ~np.isfinite(xyz).all(axis=2) | (res.T < 0) | (xyz == 0).all(axis=2)
    units_found, to_m = _units(params, xyz, warnings)
    is_model = _model_output_mask(raw, params)
    split = [_labels.split_subject(x) for x in raw]
    mapped, applied = apply_label_map(split, label_map)
    by_map = np.array([m is not None for m in mapped], dtype=bool)
    is_model &= ~by_map  # a point the label map names is a marker
    ghost = np.array([_labels.is_unlabeled(x) for _, x in split]) & ~is_model & ~by_map
    marker = ~is_model & ~ghost
    if applied:
        conversions.append("label map: " + ", ".join(applied))
    if not (marker | ghost).any():
        raise C3DFormatError("no marker points (only model outputs)", path=src)
    if missing[:, marker | ghost].all():
        raise C3DFormatError("all samples missing", path=src)
    known = known_labels() if known is None else known
    canon = [m if m is not None else _labels.canonical_label(x) for m, x in zip(mapped, raw)]

    lab_m = np.where(missing[..., None], np.nan, xyz) * to_m
    # Plausibility of the data: a typical frame's size (units/scale damage refuses the file), then single
    # wild samples (bit flips: 7e6 m) marked missing.
    points = marker | ghost
    _check_size(lab_m, marker if marker.any() else ghost, units_found, src)
    far = _far_samples(lab_m, points)
    if far.any():
        n_far, n_valid = int(far.sum()), int((~missing[:, points]).sum())
        if n_far > 0.5 * n_valid:
            raise C3DFormatError(f"implausible data: {n_far} of {n_valid} samples lie more than "
                                 f"{MAX_FROM_OTHERS_M:g} m from the other markers", path=src,
                                 hint=_scale_hint(units_found, _typical_span(lab_m[:, points])))
        why = (f"{n_far} samples lie more than {MAX_FROM_OTHERS_M:g} m from the other markers (or "
               f"{MAX_FROM_ORIGIN_M / 1000:g} km from the origin); marked missing")
        warnings.append(SUSPECT + why)
        conversions.append(why)
        missing = missing | far
        lab_m[far] = np.nan
        if missing[:, points].all():
            raise C3DFormatError("all samples missing", path=src)

    # Lab up axis: detected on the labeled markers of every subject together (one lab frame per file).
    if up_axis is None:
        hint = str(_first(params, "POINT", "Y_SCREEN", "") or "") or None
        use = marker if marker.any() else ghost
        axis, how = detect_up_axis(lab_m[:, use], [c for c, u in zip(canon, use) if u], hint=hint)
    else:
        axis, how = parse_axis(up_axis), "given"
    rot = lab_to_y_up(axis)
    if to_m != 1.0:
        conversions.append(f"{units_found} -> m")
    if axis != "+Y":
        conversions.append(f"{axis}-up -> +Y-up ({how})")
    project = lab_m @ rot.T  # (T, K, 3) metres, Y up

    # Subjects: by prefix. Unprefixed labeled points join the only subject, or form their own trial.
    prefixes = sorted({s for (s, _), m in zip(split, marker) if m and s is not None})
    groups: dict[str | None, list[int]] = {p: [] for p in prefixes}
    for i, ((s, _), m) in enumerate(zip(split, marker)):
        if not m:
            continue
        key = s if s is not None else (prefixes[0] if len(prefixes) == 1 else None)
        groups.setdefault(key, []).append(i)
    ghosts = np.flatnonzero(ghost)
    has_data = ~missing.all(axis=0)
    descriptions = (_str_list(params, "POINT", "DESCRIPTIONS") + [""] * K)[:K]
    occurrence: dict[tuple[str | None, str], int] = {}
    map_keys = []  # 'RKNE#2': how a label map names each point (for the duplicate recipe)
    for subj, name in split:
        norm = _labels.normalize_label(name)
        n = occurrence[(subj, norm)] = occurrence.get((subj, norm), 0) + 1
        map_keys.append(f"{name}#{n}")
    header: Any = parsed.get("header")
    first = int(parsed.get("first_frame", 0))
    meta = {
        "manufacturer": _first(params, "MANUFACTURER", "COMPANY", "") or "",
        "software": _first(params, "MANUFACTURER", "SOFTWARE", "") or "",
        "processor": getattr(header, "processor", ""),
        "header_frames": expected,
        "analog_channels": parsed.get("analog", {}).get("channels", 0),
        "analog_rate_hz": parsed.get("analog", {}).get("rate_hz", 0.0),
        "up_axis_method": how,
        "points_total": K,
        "subject_names": [n.strip() for n in _str_list(params, "SUBJECTS", "NAMES") if n.strip()],  # subject id
    }
    trials = []
    for subject, idx in groups.items():
        if not idx and subject is None:
            continue
        idx_arr = np.asarray(idx, dtype=int)
        keep = np.ones(len(idx), dtype=bool)
        names, keep, dup_warn = _resolve_duplicates([canon[i] for i in idx], keep, has_data[idx_arr], known, src,
                                                    descriptions=[descriptions[i] for i in idx],
                                                    keys=[map_keys[i] for i in idx])
        sel = idx_arr[keep]
        names = [n for n, k in zip(names, keep) if k]
        mo_idx = [i for i in np.flatnonzero(is_model) if split[i][0] in (subject, None) or len(groups) == 1]
        mo_names: dict[str, int] = {}
        for i in mo_idx:
            n = split[i][1] or f"output{i}"
            mo_names[n if n not in mo_names else f"{n}#{i}"] = i
        ev, ev_warn = _events(params, parsed, rate, first, T, subject, len(groups))
        m = missing[:, sel]
        label_names = names
        seen = [n for n, col in zip(names, (~m).any(axis=0)) if col and n in known]
        parts = _labels_parts(seen)
        if seen and parts:  # a body, but some parts carry no marker: the fit leaves them at rest
            ev_warn = ev_warn + [f"no known marker on: {', '.join(parts)}"]
        trials.append(Trial(
            source=src,
            subject=subject,
            rate_hz=rate,
            first_frame=first,
            labels=tuple(label_names),
            raw_labels=tuple(raw[i] for i in sel),
            markers=np.where(m[..., None], np.nan, project[:, sel]),
            missing=m,
            residuals=res.T[:, sel] * to_m,
            unlabeled=project[:, ghosts],
            unlabeled_labels=tuple(raw[i] for i in ghosts),
            events=tuple(ev),
            model_outputs={n: xyz[:, i].copy() for n, i in mo_names.items()},
            units_found=units_found,
            up_axis_found=axis,
            conversions=tuple(conversions),
            unknown_labels=tuple(sorted({n for n in label_names if n.split("#")[0] not in known})),
            warnings=tuple(warnings + dup_warn + ev_warn),
            meta=dict(meta),
        ))
    if not trials:  # only ghosts: one trial with no labeled markers keeps them
        ev, ev_warn = _events(params, parsed, rate, first, T, None, 1)
        trials.append(Trial(
            source=src, subject=None, rate_hz=rate, first_frame=first, labels=(), raw_labels=(),
            markers=np.zeros((T, 0, 3)), missing=np.zeros((T, 0), dtype=bool), residuals=np.zeros((T, 0)),
            unlabeled=project[:, ghosts], unlabeled_labels=tuple(raw[i] for i in ghosts), events=tuple(ev),
            model_outputs={}, units_found=units_found, up_axis_found=axis, conversions=tuple(conversions),
            unknown_labels=(), warnings=tuple(warnings + ev_warn + ["no labeled markers: every point is unlabeled"]),
            meta=dict(meta),
        ))
    return _check_heights(trials, units_found, src)


def _check_heights(trials: list[Trial], units: str, src: str) -> list[Trial]:
    """Refuse a file in which no body is under MAX_BODY_HEIGHT_M tall; warn about the ones that are not
    (a prop on its own prefix can be tall; a person cannot)."""
    heights = [(i, _body_height(t.markers)) for i, t in enumerate(trials) if t.num_markers]
    tall = [(i, h) for i, h in heights if not h <= MAX_BODY_HEIGHT_M]
    if not tall:
        return trials
    if len(tall) == len(heights):
        i, h = tall[0]
        who = f"subject {trials[i].subject}" if trials[i].subject else "the body"
        raise C3DFormatError(f"implausible body: {who} is {h:,.4g} m tall (median over frames)", path=src,
                             hint=_scale_hint(units, h))
    out = list(trials)
    for i, h in tall:
        why = f"subject {out[i].subject} is {h:,.4g} m tall (median over frames): a prop, or damaged data?"
        out[i] = replace(out[i], warnings=out[i].warnings + (SUSPECT + why,), conversions=out[i].conversions + (why,))
    return out


def read_trials(path: str | Path, *, up_axis: str | None = None, safe: bool = True,
                timeout_s: float | None = None, memory_mb: int | None = None, reader: Any = None,
                allow_truncated: bool = False, label_map: dict[str, str] | None = None) -> list[Trial]:
    """All subjects' Trials in one C3D file (metres, Y up).

    safe=True (the default) parses in a capped child process (`safe_read`); `reader` reuses a
    `SafeReader` across a batch. safe=False parses in this process: only for files you trust.
    """
    if safe:
        kwargs = {k: v for k, v in (("timeout_s", timeout_s), ("memory_mb", memory_mb)) if v is not None}
        parsed = safe_parse(path, reader=reader, allow_truncated=allow_truncated, **kwargs)
    else:
        precheck(path, allow_truncated=allow_truncated)
        parsed = parse_c3d(path)
    return trials_from_parsed(parsed, path, up_axis=up_axis, allow_truncated=allow_truncated, label_map=label_map)


def read_trial(path: str | Path, *, subject: str | None = None, **kwargs: Any) -> Trial:
    """The Trial of one subject (the only one, or `subject`); `UserInputError` when the choice is ambiguous."""
    from core.errors import UserInputError

    trials = read_trials(path, **kwargs)
    if subject is not None:
        for t in trials:
            if t.subject == subject:
                return t
        raise UserInputError(f"no subject {subject!r} in the file (found: {', '.join(str(t.subject) for t in trials)})",
                             path=path)
    if len(trials) > 1:
        raise UserInputError(f"{len(trials)} subjects in the file ({', '.join(str(t.subject) for t in trials)})",
                             path=path, hint="pass subject= or use read_trials")
    return trials[0]
