"""Read C3D files into `Trial`s (metres, Y up, NaN + mask for missing), one per subject.

Two steps, so that the risky one can run in a child process (see `safe_read`):
1. `parse_c3d(path) -> dict`: ezc3d reads the file; the result is plain numpy arrays and Python values
   (picklable), nothing interpreted. ezc3d can crash, hang or allocate without bound on damaged files.
2. `trials_from_parsed(parsed, ...) -> list[Trial]`: pure numpy; labels, subjects, units, up axis,
   missing samples, model outputs, events; refuses files with nothing usable (`C3DFormatError`).

`read_trials(path)` does both, by default through the safe child-process reader.

Conventions found in real files and how they are handled:
- first frame: the C3D header stores it 1-based; ezc3d and `Trial.first_frame` are 0-based, so stored
  frame i was captured at time (first_frame + i) / rate. Vicon event times follow the same clock, so
  an event at time t sits at index round(t * rate) - first_frame (checked against the Vicon files).
- EVENT:TIMES is (2, N): minutes and seconds; the time is minutes * 60 + seconds.
- Event names: EVENT:LABELS, or EVENT:CONTEXTS when LABELS is empty (Motion Analysis Cortex).
- Duplicated labels: a copy that never carries data is dropped (warning). Copies that carry data are
  refused when the label is a known layout label (a fit cannot tell which one is the marker); copies of
  other labels (virtual points) are kept, the later ones renamed 'LABEL#2', ... (warning).
"""
from __future__ import annotations

import logging
import re
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from body.markers import labels as _labels
from mocap_ingest.axes import UNIT_TO_M, detect_up_axis, lab_to_y_up, parse_axis
from mocap_ingest.errors import C3DFormatError
from mocap_ingest.trial import Event, Trial

__all__ = ["C3DHeader", "read_header", "parse_c3d", "trials_from_parsed", "read_trials", "read_trial", "known_labels"]

log = logging.getLogger(__name__)

MODEL_OUTPUT_GROUPS = ("ANGLES", "FORCES", "MOMENTS", "POWERS", "MODELED_MARKERS", "REACTIONS")
# Plug-in Gait / CGM output names (when the file does not list them in POINT:ANGLES etc.).
_MODEL_NAME = re.compile(r"(Angles?|Forces?|Moments?|Powers?|NormalisedGRF|CentreOfMass\w*|GroundReaction\w*)$")
# Plug-in Gait / CGM bone points: segment name + Origin/Anterior/Lateral/Proximal (PELO, LFEA, PELVISCGM24O);
# a model output only when all four of a segment exist (LCLA alone is a clavicle marker in some sets).
_BONE = re.compile(r"^(\w{3,})([OALP])$")
_PROCESSORS = {84: "Intel", 85: "DEC", 86: "MIPS"}


def known_labels() -> frozenset[str]:
    """Canonical labels of every known marker layout (body.markers.known_labels), empty if unavailable."""
    from body import markers

    fn = getattr(markers, "known_labels", None)
    return frozenset(fn()) if callable(fn) else frozenset()


@dataclass(frozen=True)
class C3DHeader:
    """Facts from the 512-byte C3D header and the parameter-section start, read without ezc3d."""

    size: int                 # file size, bytes
    param_block: int          # 1-based 512-byte block of the parameter section
    processor: str            # Intel, DEC or MIPS
    num_points: int
    analog_per_frame: int     # analog samples per point frame (all channels)
    first_frame: int          # 0-based (the header stores it 1-based)
    last_frame: int           # 0-based, inclusive; 65534 means "clipped, see TRIAL:ACTUAL_END_FIELD"
    data_block: int           # 1-based block where the data starts
    is_float: bool            # POINT:SCALE < 0 in the header
    rate_hz: float

    @property
    def num_frames(self) -> int:
        return self.last_frame - self.first_frame + 1

    @property
    def expected_data_bytes(self) -> int:
        word = 4 if self.is_float else 2
        return max(self.num_frames, 0) * (4 * self.num_points + self.analog_per_frame) * word


def read_header(path: str | Path, head: bytes | None = None) -> C3DHeader:
    """Parse the C3D header (cheap sanity checks before ezc3d sees the file); C3DFormatError if it is not one."""
    path = Path(path)
    if head is None:
        with open(path, "rb") as fh:
            head = fh.read(512)
            size = path.stat().st_size
            pblock = head[0] if head else 0
            fh.seek(max(pblock - 1, 0) * 512)
            phead = fh.read(4)
    else:
        size = len(head)
        pblock = head[0] if head else 0
        phead = head[max(pblock - 1, 0) * 512: max(pblock - 1, 0) * 512 + 4]
    if size == 0:
        raise C3DFormatError("empty file (0 bytes)", path=path)
    if len(head) < 512 or head[1] != 0x50:
        first = head[:8].hex(" ")
        raise C3DFormatError(f"not a C3D file (first bytes {first})", path=path,
                             hint="a C3D file has 0x50 at byte 1")
    if pblock < 2 or len(phead) < 4:
        raise C3DFormatError(f"damaged header: parameter section at block {pblock} of a {size}-byte file", path=path)
    proc = _PROCESSORS.get(phead[3])
    if proc is None:
        raise C3DFormatError(f"damaged parameter section (processor byte {phead[3]})", path=path)
    if proc == "MIPS":
        raise C3DFormatError("MIPS/SGI (big-endian) C3D is not supported by the reader", path=path,
                             hint="re-export the file from the capture software as Intel/PC C3D")
    npts, nanalog, first1, last1, _gap, _scale, dstart, _ = struct.unpack_from("<HHHHHfHH", head, 2)
    if proc == "DEC":  # DEC F-float: swap 16-bit words, exponent bias differs by 2 (divide by 4)
        b = head[12:16]
        scale = struct.unpack("<f", bytes([b[2], b[3], b[0], b[1]]))[0] / 4.0
        b = head[20:24]
        rate = struct.unpack("<f", bytes([b[2], b[3], b[0], b[1]]))[0] / 4.0
    else:
        scale = struct.unpack_from("<f", head, 12)[0]
        rate = struct.unpack_from("<f", head, 20)[0]
    return C3DHeader(size=size, param_block=pblock, processor=proc, num_points=npts, analog_per_frame=nanalog,
                     first_frame=max(first1 - 1, 0), last_frame=last1 - 1, data_block=dstart,
                     is_float=scale < 0, rate_hz=float(rate))


def _param_value(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, (list, tuple)):
        return [str(v) for v in value]
    return value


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
    c = ezc3d.c3d(str(path), extract_forceplat_data=False)
    params: dict[str, dict[str, Any]] = {}
    for gname, group in c["parameters"].items():
        params[gname] = {p: _param_value(v.get("value")) for p, v in group.items()
                         if p != "__METADATA__" and isinstance(v, dict)}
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
        "header_events": {"times": list(hev.get("events_time", ()) or ()), "labels": list(hev.get("events_label", ()) or ())},
        # analog channels stay in the raw bytes (the store keeps them); the trial records what there is
        "analog": {"channels": int(analogs.shape[1]) if analogs.ndim == 3 else 0,
                   "rate_hz": float(analog_rate[0]) if analog_rate.size else 0.0,
                   "labels": list(params.get("ANALOG", {}).get("LABELS", []) or [])[:2000]},
        "has_rotations": "ROTATION" in params,
    }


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
    with np.errstate(invalid="ignore"):
        span = np.nanmax(np.abs(pts)) if np.isfinite(pts).any() else 0.0
    guess = "mm" if span > 50 else "m"
    warnings.append(f"POINT:UNITS {raw!r} not understood; assumed {guess} from the data range")
    return raw or guess, UNIT_TO_M[guess]


def _resolve_duplicates(canon: list[str], keep: np.ndarray, has_data: np.ndarray, known: frozenset[str],
                        path: str) -> tuple[list[str], np.ndarray, list[str]]:
    """Drop empty copies, refuse conflicting copies of known labels, rename the rest. Works on one subject."""
    warnings: list[str] = []
    canon = list(canon)
    keep = keep.copy()
    seen: dict[str, list[int]] = {}
    for i, c in enumerate(canon):
        if keep[i]:
            seen.setdefault(c, []).append(i)
    dropped, renamed, refused = [], [], []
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
                refused.append(c)
            for n, i in enumerate(live[1:], start=2):
                canon[i] = f"{c}#{n}"
                renamed.append(c)
    if refused:
        raise C3DFormatError(f"duplicated labels {', '.join(sorted(set(refused)))} (several copies carry data, "
                             "cannot tell which is the marker)", path=path,
                             hint="relabel the file in the capture software")
    if dropped:
        warnings.append(f"duplicated labels {', '.join(sorted(set(dropped)))}: empty copies dropped")
    if renamed:
        warnings.append(f"duplicated labels {', '.join(sorted(set(renamed)))}: later copies renamed LABEL#2, ...")
    return canon, keep, warnings


def trials_from_parsed(parsed: dict[str, Any], source: str | Path, *, up_axis: str | None = None,
                       known: frozenset[str] | None = None, allow_truncated: bool = False) -> list[Trial]:
    """Interpret `parse_c3d` output: one Trial per subject prefix. C3DFormatError when nothing is usable.

    up_axis: the lab's up axis ('+Z', 'Y', ...) to override detection; None detects it from the data.
    allow_truncated: keep the frames a short file holds (with a warning) instead of refusing it.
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
    rate = float(_first(params, "POINT", "RATE", parsed.get("header_rate", 0.0)) or 0.0)
    if not np.isfinite(rate) or rate <= 0:
        raise C3DFormatError(f"POINT:RATE is {rate:g}", path=src, hint="the frame rate must be > 0")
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
    ghost = np.array([_labels.is_unlabeled(x) for _, x in split]) & ~is_model
    marker = ~is_model & ~ghost
    if not (marker | ghost).any():
        raise C3DFormatError("no marker points (only model outputs)", path=src)
    if missing[:, marker | ghost].all():
        raise C3DFormatError("all samples missing", path=src)
    known = known_labels() if known is None else known
    canon = [_labels.canonical_label(x) for x in raw]

    # Lab up axis: detected on the labeled markers of every subject together (one lab frame per file).
    lab_m = np.where(missing[..., None], np.nan, xyz) * to_m
    if up_axis is None:
        hint = str(_first(params, "POINT", "Y_SCREEN", "") or "") or None
        use = marker if marker.any() else ghost
        axis, how = detect_up_axis(lab_m[:, use], [c for c, u in zip(canon, use) if u], hint=hint)
    else:
        axis, how = parse_axis(up_axis), "given"
    rot = lab_to_y_up(axis)
    conversions = []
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
        names, keep, dup_warn = _resolve_duplicates([canon[i] for i in idx], keep, has_data[idx_arr], known, src)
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
    return trials


def read_trials(path: str | Path, *, up_axis: str | None = None, safe: bool = True,
                timeout_s: float | None = None, memory_mb: int | None = None, reader: Any = None,
                allow_truncated: bool = False) -> list[Trial]:
    """All subjects' Trials in one C3D file (metres, Y up).

    safe=True (the default) parses in a capped child process (`safe_read`); `reader` reuses a
    `SafeReader` across a batch. safe=False parses in this process: only for files you trust.
    """
    if safe:
        from mocap_ingest.safe_read import safe_parse

        kwargs = {k: v for k, v in (("timeout_s", timeout_s), ("memory_mb", memory_mb)) if v is not None}
        parsed = safe_parse(path, reader=reader, allow_truncated=allow_truncated, **kwargs)
    else:
        from mocap_ingest.safe_read import precheck

        precheck(path, allow_truncated=allow_truncated)
        parsed = parse_c3d(path)
    return trials_from_parsed(parsed, path, up_axis=up_axis, allow_truncated=allow_truncated)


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
