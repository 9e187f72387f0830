"""Fuzz `sportscap ingest` with mutated real C3D files; prints tracebacks, refusals, acceptances and whether
accepted data are plausible.

    python bench/fuzz_c3d.py --cases 2000 --jobs 2   # the full run quoted in the README
    python bench/fuzz_c3d.py --cases 100 --jobs 1 --budget-s 60

Every case is one mutated copy of a real file (the shared C3D files up to --max-size-mb) run through the
command line exactly as a technician types it: `cli.main(["ingest", CASE, "--store", S, ...])` in this
process (stdout strict UTF-8 like a terminal, stderr captured), so the reader, the plausibility checks,
the store (HDF5 arrays, catalog) and the printed table are all on the path. One thing differs from a
shell: the capped parser worker is kept across cases (SafeReader.close is a no-op here), else each case
would pay a worker start-up.

Mutation kinds (one per case, picked at random):
- flip: bit flips, mostly in the header and parameter section
- truncate: the file cut short
- header: a header field (parameter block, points, analog, first/last frame, scale, data start, rate) set
  to an extreme or shifted value; or a type/dimension byte of the parameter section
- param: one parameter record set to a damaged value: POINT:RATE (1e-6, 4.6e-41, 1e9 Hz, ...),
  POINT:UNITS ("m" on mm data and back), POINT:SCALE (3e31, sign, x1000), POINT:USED/FRAMES/DATA_START,
  TRIAL:ACTUAL_START_FIELD, EVENT:TIMES, ANALOG:RATE
- text: non-UTF-8 (Latin-1) bytes in labels, the subject prefix, event labels/contexts, descriptions, the
  manufacturer, and in 1 of 3 such cases in the file name itself ("D\\xe9rrick", "\\xc9PAULE")
- data: sample words of the data section flipped or overwritten (huge coordinates)
- section: a whole section spliced: another file's parameter section or data over this one's, a parameter
  block duplicated, another file's header
- splice: a chunk of random bytes or of another file written over or inserted

Outcomes per case: traceback (an exception other than the CLI's one-line error escaped `cli.main`: a bug),
refused (exit 1, one line naming the file), accepted. Each accepted trial is read back from the store
and judged against the unmutated file:
- implausible: the frame rate differs from the original's (or is outside 0.5 Hz..100 kHz); the body's
  median height (vertical extent of its labeled markers) is over 3 m and 1.5x the original's; a stored
  sample lies more than 100 m from its frame's median point or more than 10 km from the origin.
  Each such trial must carry a warning saying so (a word of the kind: rate / tall, units, scale /
  100 m, missing); otherwise it counts as "accepted, implausible, unflagged" (must be 0).
- also reported (wrong but not implausible): a first frame or frame count that differs from the
  original's, flagged or not.
Also: refusal lines that are not one line or do not name the file, and orphan files in the store.
"""
from __future__ import annotations

import argparse
import collections
import contextlib
import io
import json
import os
import re
import struct
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

DEFAULT_DIR = REPO.parent / "shared" / "data" / "c3d"
KINDS = {"flip": 0.13, "truncate": 0.05, "header": 0.17, "param": 0.25, "text": 0.15, "data": 0.10,
         "section": 0.08, "splice": 0.07}
FLAG_WORDS = {"rate": ("rate",), "height": ("tall", "units", "scale"), "spread": ("100 m", "10 km", "missing"),
              "first_frame": ("first frame",), "frames": ("frames",)}


# ------------------------------------------------------------------ the file's structure
def params_index(data: bytes) -> dict[tuple[str, str], tuple[int, int, list[int]]]:
    """(GROUP, PARAM) -> (byte offset of the data, type, dims) for every parameter record it can walk."""
    out: dict[tuple[str, str], tuple[int, int, list[int]]] = {}
    if len(data) < 512:
        return out
    pb = data[0]
    off = max(pb - 1, 0) * 512 + 4
    groups: dict[int, str] = {}
    raw = []
    try:
        for _ in range(4000):
            if off + 2 >= len(data):
                break
            n, gid = struct.unpack_from("bb", data, off)
            if n == 0:
                break
            name = data[off + 2: off + 2 + abs(n)].decode("latin1")
            p = off + 2 + abs(n)
            nxt = struct.unpack_from("<h", data, p)[0]
            if gid < 0:
                groups[-gid] = name
            else:
                t = struct.unpack_from("b", data, p + 2)[0]
                nd = data[p + 3]
                dims = list(data[p + 4: p + 4 + nd])
                raw.append((gid, name, p + 4 + nd, t, dims))
            if nxt <= 0:
                break
            off = p + nxt
    except (struct.error, IndexError):
        pass
    for gid, name, at, t, dims in raw:
        out[(groups.get(gid, str(gid)), name)] = (at, t, dims)
    return out


def _sections(data: bytes) -> tuple[int, int]:
    """(parameter section start, data section start) in bytes."""
    pb = data[0]
    dstart = struct.unpack_from("<H", data, 16)[0]
    return max(pb - 1, 0) * 512, max(dstart - 1, 0) * 512


# ------------------------------------------------------------------ mutations
def _flip(data: bytearray, rng, donors) -> str:
    n = int(rng.integers(1, 9))
    hot = min(len(data), 4096)
    for _ in range(n):
        pos = int(rng.integers(0, hot)) if rng.random() < 0.8 else int(rng.integers(0, len(data)))
        data[pos] ^= 1 << int(rng.integers(0, 8))
    return f"flip x{n}"


def _truncate(data: bytearray, rng, donors) -> str:
    keep = int(rng.integers(0, len(data)))
    del data[keep:]
    return "truncate"


_HEADER_FIELDS = {"param_block": (0, "B"), "points": (2, "<H"), "analog": (4, "<H"), "first": (6, "<H"),
                  "last": (8, "<H"), "gap": (10, "<H"), "scale": (12, "<f"), "data_start": (16, "<H"),
                  "rate": (20, "<f")}


def _header(data: bytearray, rng, donors) -> str:
    name = str(rng.choice(list(_HEADER_FIELDS) + ["first_shift", "rate_scaled", "scale_sign", "param_type"]))
    if name == "first_shift":  # a plausible-looking first frame (the last frame left as it was)
        k = int(rng.choice([-100, -5, -1, 1, 3, 50, 1000]))
        v = struct.unpack_from("<H", data, 6)[0]
        struct.pack_into("<H", data, 6, int(np.clip(v + k, 0, 65535)))
        return f"header first frame {k:+d}"
    if name == "rate_scaled":
        f = float(rng.choice([0.5, 2.0, 1e-6, 1e9, 1.2]))
        struct.pack_into("<f", data, 20, struct.unpack_from("<f", data, 20)[0] * f)
        return f"header rate x{f:g}"
    if name == "scale_sign":  # float <-> integer data
        struct.pack_into("<f", data, 12, -struct.unpack_from("<f", data, 12)[0])
        return "header scale sign"
    if name in _HEADER_FIELDS:
        off, fmt = _HEADER_FIELDS[name]
        if fmt == "<f":
            val = float(rng.choice([0.0, -0.0, 1e30, -1e30, float("nan"), float("inf"), -1.0, 1e-30, 4.6e-41]))
        else:
            top = 255 if fmt == "B" else 65535
            val = int(rng.choice([0, 1, 2, top, top - 1, int(rng.integers(0, top + 1))]))
        if len(data) >= off + struct.calcsize(fmt):
            struct.pack_into(fmt, data, off, val)
        return f"header {name}"
    start = _sections(bytes(data))[0] + 4  # a type or dimension byte somewhere in the parameters
    if start + 64 < len(data):
        pos = start + int(rng.integers(0, min(4096, len(data) - start)))
        data[pos] = int(rng.choice([0, 1, 2, 4, 127, 128, 255, int(rng.integers(0, 256))]))
    return "header param_type"


def _put_text(data: bytearray, at: int, width: int, text: bytes) -> None:
    data[at:at + width] = text[:width].ljust(width, b" ")


def _param(data: bytearray, rng, donors) -> str:
    idx = params_index(bytes(data))
    choices = [k for k in (("POINT", "RATE"), ("POINT", "UNITS"), ("POINT", "SCALE"), ("POINT", "USED"),
                           ("POINT", "FRAMES"), ("POINT", "DATA_START"), ("TRIAL", "ACTUAL_START_FIELD"),
                           ("EVENT", "TIMES"), ("ANALOG", "RATE")) if k in idx]
    if not choices:
        return _header(data, rng, donors)
    key = choices[int(rng.integers(0, len(choices)))]
    at, t, dims = idx[key]
    name = f"{key[0]}:{key[1]}"
    if t == 4 and at + 4 <= len(data):
        cur = struct.unpack_from("<f", data, at)[0]
        if key == ("POINT", "RATE"):
            val = float(rng.choice([1e-6, 4.6e-41, 1e9, 0.0, -cur, cur * 2, cur / 2, cur + 1, float("nan")]))
        elif key == ("POINT", "SCALE"):
            val = float(rng.choice([3e31, -3e31, 1e-30, 0.0, -cur, cur * 1000, cur * 2]))
        elif key == ("EVENT", "TIMES"):
            val = float(rng.choice([float("nan"), -1.0, 1e9, 1e-40, cur + 5]))
        else:
            val = float(rng.choice([0.0, 1e9, -1.0, cur * 3]))
        struct.pack_into("<f", data, at, val)
        return f"param {name}={val:g}"
    if t == 2 and at + 2 <= len(data):
        cur = struct.unpack_from("<H", data, at)[0]
        val = int(rng.choice([0, 1, cur + 1, max(cur - 1, 0), 65535, cur + 7, cur * 2 % 65536]))
        struct.pack_into("<H", data, at, val)
        return f"param {name}={val}"
    if t == -1 and key == ("POINT", "UNITS") and dims:
        width = dims[0]
        cur = bytes(data[at:at + width]).strip().lower()
        new = {b"mm": b"m", b"m": b"mm"}.get(cur, b"m")
        new = new if rng.random() < 0.8 else bytes(rng.choice([b"cm", b"in", b"\xb5m", b"  "]))
        if width < len(new.strip()):  # "m" field too narrow for "mm": keep the field, say so
            new = b"m" if cur != b"m" else b"c"
        _put_text(data, at, width, new)
        return f"param {name}={new.strip().decode('latin1')!r}"
    return f"param {name} (type {t}: untouched)"


_LATIN1 = [b"\xe9", b"\xc9", b"\xe8", b"\xfc", b"\xb0", b"\xa0", b"\xff", b"\x80"]


def _text(data: bytearray, rng, donors) -> str:
    idx = params_index(bytes(data))
    targets = [k for k in (("POINT", "LABELS"), ("POINT", "DESCRIPTIONS"), ("EVENT", "LABELS"),
                           ("EVENT", "CONTEXTS"), ("MANUFACTURER", "COMPANY"), ("SUBJECTS", "NAMES"),
                           ("ANALOG", "LABELS"), ("POINT", "UNITS")) if k in idx and idx[k][1] == -1 and idx[k][2]]
    prefix = _prefix_of(data, idx)
    if prefix and rng.random() < 0.4:  # the subject prefix, everywhere it is written: "Derrick:" -> "D\xe9rrick:"
        i = int(rng.integers(0, len(prefix) - 1))
        new = prefix[:i] + _LATIN1[int(rng.integers(0, 2))] + prefix[i + 1:]
        data[:] = bytes(data).replace(prefix, new)
        return f"text prefix {prefix.decode('latin1')!r}"
    if not targets:
        return _flip(data, rng, donors)
    key = targets[int(rng.integers(0, len(targets)))]
    at, _t, dims = idx[key]
    width = dims[0]
    count = int(np.prod(dims[1:])) if len(dims) > 1 else 1
    hits = int(rng.integers(1, 4))
    for _ in range(hits):
        j = int(rng.integers(0, max(count, 1)))
        pos = at + j * width + int(rng.integers(0, max(width, 1)))
        if pos < len(data):
            data[pos:pos + 1] = _LATIN1[int(rng.integers(0, len(_LATIN1)))]
    return f"text {key[0]}:{key[1]} x{hits}"


def _prefix_of(data: bytearray, idx) -> bytes | None:
    if ("POINT", "LABELS") not in idx:
        return None
    at, t, dims = idx[("POINT", "LABELS")]
    if t != -1 or not dims:
        return None
    first = bytes(data[at:at + dims[0]])
    return first[:first.index(b":") + 1] if b":" in first and first.index(b":") > 1 else None


def _data(data: bytearray, rng, donors) -> str:
    head = bytes(data[:512])
    _p, dat = _sections(bytes(data))
    if dat >= len(data) - 16:
        return _flip(data, rng, donors)
    is_float = struct.unpack_from("<f", head, 12)[0] < 0
    n = int(rng.integers(1, 40))
    how = str(rng.choice(["exponent", "overwrite", "run"]))
    for _ in range(n if how != "run" else 1):
        pos = dat + 4 * int(rng.integers(0, (len(data) - dat) // 4 - 1))
        if how == "exponent":  # high bits of a float exponent or of an int16 coordinate
            data[pos + (3 if is_float else 1)] ^= 1 << int(rng.integers(4, 7))
        elif how == "overwrite":
            struct.pack_into("<f" if is_float else "<h", data, pos,
                             float(rng.choice([1e30, -6e34, 7e9, 3.4e38])) if is_float else int(rng.choice([32767, -32768])))
        else:  # a run of one value over many words
            m = int(rng.integers(16, 4096))
            val = struct.pack("<f", 7e6) if is_float else struct.pack("<h", 32767) * 2
            end = min(pos + 4 * m, len(data))
            data[pos:end] = (val * m)[: end - pos]
    return f"data {how} x{n if how != 'run' else 1}"


def _section(data: bytearray, rng, donors) -> str:
    donor = donors[int(rng.integers(0, len(donors)))]
    if len(donor) < 1024 or len(data) < 1024:
        return _splice(data, rng, donors)
    p0, d0 = _sections(bytes(data))
    q0, e0 = _sections(donor)
    how = str(rng.choice(["params", "data", "dup_block", "header"]))
    if how == "params" and p0 < d0 and q0 < e0:
        data[p0:d0] = donor[q0:e0]
        return "section params from another file"
    if how == "data" and d0 < len(data) and e0 < len(donor):
        data[d0:] = donor[e0:e0 + (len(data) - d0)]
        return "section data from another file"
    if how == "dup_block" and p0 + 512 <= len(data):
        data[p0 + 512:p0 + 512] = data[p0:p0 + 512]
        return "section parameter block duplicated"
    data[:512] = donor[:512]
    return "section header from another file"


def _splice(data: bytearray, rng, donors) -> str:
    n = int(rng.integers(1, 4096))
    if rng.random() < 0.5:
        chunk = rng.bytes(n)
    else:
        d = donors[int(rng.integers(0, len(donors)))]
        s = int(rng.integers(0, max(len(d) - n, 1)))
        chunk = d[s:s + n]
    pos = int(rng.integers(0, max(len(data), 1)))
    if rng.random() < 0.5:
        data[pos:pos] = chunk
        return "splice insert"
    data[pos:pos + len(chunk)] = chunk
    return "splice overwrite"


MUTATE = {"flip": _flip, "truncate": _truncate, "header": _header, "param": _param, "text": _text,
          "data": _data, "section": _section, "splice": _splice}


# ------------------------------------------------------------------ judging what was accepted
def _height(markers: np.ndarray) -> float:
    """Median over frames of the vertical (Y) extent of the valid markers (frames with >= 2 of them)."""
    y = markers[..., 1]
    ok = np.isfinite(y)
    enough = ok.sum(axis=1) >= 2
    if not enough.any():
        return 0.0
    with np.errstate(invalid="ignore"):
        ext = np.nanmax(np.where(ok, y, np.nan)[enough], axis=1) - np.nanmin(np.where(ok, y, np.nan)[enough], axis=1)
    return float(np.median(ext))


def _spread(points: np.ndarray) -> float:
    """Largest distance of a valid sample from its frame's median valid point (m); also |coordinate|."""
    if points.size == 0:
        return 0.0
    ok = np.isfinite(points).all(axis=2)
    if not ok.any():
        return 0.0
    with np.errstate(invalid="ignore", over="ignore"), warnings_off():
        med = np.nanmedian(np.where(ok[..., None], points, np.nan), axis=1, keepdims=True)
        d = np.linalg.norm(points - med, axis=2)
    d = np.where(ok & np.isfinite(d), d, 0.0)
    far = float(d.max())
    absmax = float(np.abs(np.where(ok[..., None], points, 0.0)).max())
    return far if absmax <= 1e4 else max(far, absmax)


@contextlib.contextmanager
def warnings_off():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def _reference(trials) -> dict:
    return {t.subject: {"rate": t.rate_hz, "first": t.first_frame, "frames": t.num_frames,
                        "height": _height(t.markers)} for t in trials}


def judge(trial, ref: dict | None) -> tuple[list[str], list[str]]:
    """(implausible kinds, wrong-but-plausible kinds) of one stored trial."""
    bad, odd = [], []
    r = None
    if ref:
        r = ref.get(trial.subject) or next(iter(ref.values()))
    if not (0.5 <= trial.rate_hz <= 1e5) or (r and abs(trial.rate_hz - r["rate"]) > 1e-3 * r["rate"]):
        bad.append("rate")
    h = _height(trial.markers)
    if h > 3.0 and (r is None or h > 1.5 * r["height"]):
        bad.append("height")
    pts = np.concatenate([trial.markers, trial.unlabeled], axis=1) if trial.unlabeled.size else trial.markers
    s = _spread(pts)
    if s > 100.0:
        bad.append("spread")
    if r and trial.first_frame != r["first"]:
        odd.append("first_frame")
    if r and trial.num_frames != r["frames"]:
        odd.append("frames")
    return bad, odd


def flagged(trial, kind: str) -> bool:
    text = " ".join(trial.warnings).lower()
    return any(w in text for w in FLAG_WORDS[kind])


# ------------------------------------------------------------------ running one shard
_SLUG = re.compile(r"[^A-Za-z0-9._-]+")


def _case_name(i: int, kind: str, rng) -> str:
    """The case's file name; a third of the text cases get non-UTF-8 bytes in the name itself."""
    base = f"c{i:05d}"
    if kind == "text" and rng.random() < 1 / 3:
        word = [b"D\xe9rrick", b"\xc9PAULE", b"saut_\xe0_ski"][int(rng.integers(0, 3))]
        return os.fsdecode(base.encode() + b"_" + word + b".c3d")
    return base + ".c3d"


def _kept_reader(timeout_s: float, memory_mb: int):
    """One SafeReader for the whole shard, handed to every `ingest` call (its close is a no-op there)."""
    from mocap_ingest.safe_read import SafeReader

    class Kept(SafeReader):
        def __exit__(self, *exc) -> None:
            pass

    kept = Kept(timeout_s=timeout_s, memory_mb=memory_mb)
    return kept, (lambda **kw: kept)


def run_shard(args, shard: int, nshards: int) -> dict:
    import mocap_ingest.safe_read as safe_read
    from cli import main as cli_main
    from core.errors import SportscapError
    from mocap_ingest.c3d_read import read_trials
    from mocap_ingest.store import Store

    files = sorted(p for p in args.dir.rglob("*.c3d") if p.stat().st_size <= args.max_size_mb * 1e6)
    donors = [p.read_bytes() for p in files]
    kept, factory = _kept_reader(args.timeout, args.memory_mb)
    safe_read.SafeReader = factory  # ingest_paths builds its reader through this name
    refs: dict[int, dict | None] = {}
    out = {"cases": 0, "outcomes": collections.Counter(), "reasons": collections.Counter(),
           "kinds": collections.defaultdict(collections.Counter), "tracebacks": [], "unflagged": [],
           "implausible_flagged": collections.Counter(), "odd": collections.Counter(), "odd_flagged": collections.Counter(),
           "bad_lines": [], "worst_s": 0.0, "worst_case": "", "restarts": 0, "orphans": 0}
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="fuzz_c3d.") as tmp:
        cases = Path(tmp) / "lab"
        cases.mkdir()
        store = Path(tmp) / "store"
        for i in range(shard, args.cases, nshards):
            if args.budget_s is not None and time.perf_counter() - t_start > args.budget_s:
                break
            rng = np.random.default_rng([args.seed, i])
            k = int(rng.integers(0, len(files)))
            kind = str(rng.choice(list(KINDS), p=np.array(list(KINDS.values())) / sum(KINDS.values())))
            data = bytearray(donors[k])
            desc = MUTATE[kind](data, rng, donors)
            path = cases / _case_name(i, kind, rng)
            path.write_bytes(bytes(data))
            label = f"#{i} {files[k].relative_to(args.dir)} {desc}"
            if k not in refs:
                try:
                    refs[k] = _reference(read_trials(files[k], reader=kept))
                except SportscapError:
                    refs[k] = None
            stdout = io.TextIOWrapper(io.BytesIO(), encoding="utf-8", errors="strict")  # a terminal's
            stderr = io.StringIO()
            t0 = time.perf_counter()
            try:
                with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
                    rc = cli_main(["ingest", str(path), "--store", str(store), "--timeout", str(args.timeout),
                                   "--memory-mb", str(args.memory_mb)])
                    stdout.flush()
            except Exception as exc:  # escaped the CLI's error handling: a traceback for the user
                tb = traceback.extract_tb(exc.__traceback__)[-1]
                out["tracebacks"].append(f"{label}: {type(exc).__name__}: {str(exc)[:160]} "
                                         f"(at {Path(tb.filename).name}:{tb.lineno})")
                out["outcomes"]["traceback"] += 1
                out["kinds"][kind]["traceback"] += 1
                rc = None
            dt = time.perf_counter() - t0
            if dt > out["worst_s"]:
                out["worst_s"], out["worst_case"] = dt, label
            out["cases"] += 1
            if rc is None:
                continue
            err = stderr.getvalue()
            if rc != 0:
                out["outcomes"]["refused"] += 1
                out["kinds"][kind]["refused"] += 1
                lines = [ln for ln in err.splitlines() if ln.startswith("failed: ")]
                if len(lines) != 1 or path.name not in lines[0].encode("utf-8", "backslashreplace").decode() \
                        and os.fsencode(path.name).decode("utf-8", "backslashreplace") not in lines[0]:
                    out["bad_lines"].append(f"{label}: {err.strip()[:200]!r}")
                msg = lines[0].split(": ", 2)[-1] if lines else err.strip()
                out["reasons"][msg.split(":")[0].split("(")[0].strip()[:40]] += 1
                continue
            out["outcomes"]["accepted"] += 1
            out["kinds"][kind]["accepted"] += 1
            with Store.open(store) as st:
                stem = f"c{i:05d}"
                recs = [r for r in st.trials() if r.name.startswith(stem)]
                trials = [st.load_trial(r.trial_id) for r in recs]
            for t in trials:
                bad, odd = judge(t, refs[k])
                for b in bad:
                    if flagged(t, b):
                        out["implausible_flagged"][b] += 1
                    else:
                        out["unflagged"].append(f"{label}: {b} (subject {t.subject}, rate {t.rate_hz:g}, "
                                                f"height {_height(t.markers):.3g} m)")
                for o in odd:
                    out["odd"][o] += 1
                    out["odd_flagged"][o] += flagged(t, o)
        out["restarts"] = kept.restarts
        kept.close()
        if store.exists():
            with Store.open(store) as st:
                out["orphans"] = len([o for o in st.verify(rehash=False).orphans if not o.startswith("tmp/")])
    out["seconds"] = time.perf_counter() - t_start
    return out


def _merge(parts: list[dict]) -> dict:
    tot: dict = {"cases": 0, "outcomes": collections.Counter(), "reasons": collections.Counter(),
                 "kinds": collections.defaultdict(collections.Counter), "tracebacks": [], "unflagged": [],
                 "implausible_flagged": collections.Counter(), "odd": collections.Counter(),
                 "odd_flagged": collections.Counter(), "bad_lines": [], "worst_s": 0.0, "worst_case": "",
                 "restarts": 0, "orphans": 0}
    for p in parts:
        tot["cases"] += p["cases"]
        for key in ("outcomes", "reasons", "implausible_flagged", "odd", "odd_flagged"):
            tot[key].update(p[key])
        for kind, c in p["kinds"].items():
            tot["kinds"][kind].update(c)
        for key in ("tracebacks", "unflagged", "bad_lines"):
            tot[key] += p[key]
        tot["restarts"] += p["restarts"]
        tot["orphans"] += p["orphans"]
        if p["worst_s"] > tot["worst_s"]:
            tot["worst_s"], tot["worst_case"] = p["worst_s"], p["worst_case"]
    return tot


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2, help="processes (each its own store and parser worker)")
    ap.add_argument("--dir", type=Path, default=DEFAULT_DIR, help="folder of real C3D files to mutate")
    ap.add_argument("--timeout", type=float, default=10.0, help="per-case parser timeout, s")
    ap.add_argument("--memory-mb", type=int, default=2048, help="parser memory cap, MB")
    ap.add_argument("--budget-s", type=float, default=None, help="each process stops after this many seconds")
    ap.add_argument("--max-size-mb", type=float, default=2.5, help="skip source files larger than this (speed)")
    ap.add_argument("--shard", default=None, help=argparse.SUPPRESS)  # "k/n": run one shard, print JSON
    args = ap.parse_args(argv)
    if not any(p.stat().st_size <= args.max_size_mb * 1e6 for p in args.dir.rglob("*.c3d")):
        print(f"no C3D files under {args.dir}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    if args.shard:
        k, n = (int(x) for x in args.shard.split("/"))
        print(json.dumps(run_shard(args, k, n)))
        return 0
    if args.jobs <= 1:
        parts = [run_shard(args, 0, 1)]
    else:
        base = [sys.executable, str(Path(__file__).resolve())] + [a for a in (argv if argv is not None else sys.argv[1:])]
        procs = [subprocess.Popen(base + ["--shard", f"{k}/{args.jobs}"], stdout=subprocess.PIPE, text=True)
                 for k in range(args.jobs)]
        parts = [json.loads(p.communicate()[0]) for p in procs]
    r = _merge(parts)
    wall = time.perf_counter() - t0
    oc = r["outcomes"]
    acc_trials_flagged = sum(r["implausible_flagged"].values())
    print(f"fuzz_c3d: {r['cases']} cases through `sportscap ingest` in {wall:.0f} s ({args.jobs} processes, "
          f"seed {args.seed}, timeout {args.timeout:g} s, memory cap {args.memory_mb} MB)")
    print(f"  tracebacks: {oc['traceback']}")
    print(f"  refused: {oc['refused']}   accepted: {oc['accepted']}")
    files_unflagged = len({u.split(" ", 1)[0] for u in r["unflagged"]})
    print(f"  accepted files with implausible data left unflagged: {files_unflagged} ({len(r['unflagged'])} trial-kinds)"
          f"   (flagged: {acc_trials_flagged}: " + ", ".join(f"{k} {v}" for k, v in sorted(r["implausible_flagged"].items())) + ")")
    print("  accepted, plausible but differs from the original: " + (", ".join(
        f"{k} {v} ({r['odd_flagged'][k]} flagged)" for k, v in sorted(r["odd"].items())) or "none"))
    print(f"  refusal lines not one line naming the file: {len(r['bad_lines'])}")
    print(f"  orphan files left in the stores: {r['orphans']}")
    print(f"  worker restarts (crash/timeout/memory, contained): {r['restarts']}")
    print(f"  worst time per case: {r['worst_s']:.2f} s ({r['worst_case']})")
    print("  by kind: " + "; ".join(f"{k} " + "/".join(f"{c.get(o, 0)}" for o in ("traceback", "refused", "accepted"))
                                   for k, c in sorted(r["kinds"].items())) + "  (traceback/refused/accepted)")
    print("  refusal reasons: " + ", ".join(f"{m} x{n}" for m, n in r["reasons"].most_common(14)))
    for line in r["tracebacks"][:15]:
        print("  TRACEBACK " + line)
    for line in r["unflagged"][:25]:
        print("  UNFLAGGED " + line)
    for line in r["bad_lines"][:5]:
        print("  BAD LINE " + line)
    return 1 if (oc["traceback"] or r["unflagged"]) else 0


if __name__ == "__main__":
    sys.exit(main())
