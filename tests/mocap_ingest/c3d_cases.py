"""Test helpers: small valid C3D files (through write_c3d) and byte-level edits that damage them."""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from mocap_ingest.c3d_write import write_c3d
from mocap_ingest.trial import Event

LABELS = ["LFHD", "RFHD", "C7", "LASI", "RASI", "LKNE", "RKNE", "LHEE", "RHEE", "LTOE", "RTOE"]
HEIGHTS = np.array([1.70, 1.70, 1.50, 1.00, 1.00, 0.50, 0.50, 0.05, 0.05, 0.04, 0.04])


def standing_body(T: int = 60, seed: int = 0) -> np.ndarray:
    """(T, K, 3) metres, Y up: a person-shaped cloud walking along +X (heights from HEIGHTS)."""
    rng = np.random.default_rng(seed)
    K = len(LABELS)
    side = np.array([0.1, -0.1, 0, 0.12, -0.12, 0.1, -0.1, 0.1, -0.1, 0.1, -0.1])
    m = np.zeros((T, K, 3))
    m[:, :, 0] = np.linspace(0, 1.5, T)[:, None] + rng.normal(0, 0.01, (T, K))
    m[:, :, 1] = HEIGHTS[None] + rng.normal(0, 0.005, (T, K))
    m[:, :, 2] = side[None] + rng.normal(0, 0.005, (T, K))
    return m


def write_simple(path: Path, T: int = 60, *, labels=None, rate: float = 100.0, **kw) -> Path:
    labels = list(labels or LABELS)
    m = kw.pop("markers", None)
    if m is None:
        m = standing_body(T)[:, : len(labels)]
    return write_c3d(path, m, labels, rate, **kw)


def params_index(data: bytes) -> dict[tuple[str, str], tuple[int, int, list[int]]]:
    """(GROUP, PARAM) -> (byte offset of the data, type, dims) for every parameter of a C3D file."""
    pb = data[0]
    off = (pb - 1) * 512 + 4
    groups: dict[int, str] = {}
    out = {}
    raw = []
    while off + 2 < len(data):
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
        if nxt == 0:
            break
        off = p + nxt
    for gid, name, at, t, dims in raw:
        out[(groups.get(gid, str(gid)), name)] = (at, t, dims)
    return out


def set_point_rate(path: Path, rate: float) -> None:
    """Overwrite POINT:RATE and the header rate in place (write_c3d refuses a bad rate on purpose)."""
    data = bytearray(path.read_bytes())
    struct.pack_into("<f", data, 20, rate)
    at, t, _ = params_index(bytes(data))[("POINT", "RATE")]
    assert t == 4
    struct.pack_into("<f", data, at, rate)
    path.write_bytes(bytes(data))


def set_zero_frames(path: Path) -> None:
    """Header last frame = first frame - 1 (a file that declares no frames)."""
    data = bytearray(path.read_bytes())
    first = struct.unpack_from("<H", data, 6)[0]
    struct.pack_into("<H", data, 8, max(first - 1, 0))
    path.write_bytes(bytes(data))


def rename_label(path: Path, old: str, new: str) -> None:
    """Replace a point label's bytes (same length) in the parameter section."""
    assert len(old) == len(new)
    data = path.read_bytes()
    assert data.count(old.encode()) >= 1
    path.write_bytes(data.replace(old.encode(), new.encode(), 1))


def long_events_file(path: Path) -> Path:
    """125 s at 20 Hz with first_frame 7 and events at 10 s, 61.5 s and 119.95 s (past a minute matters)."""
    T, rate = 2500, 20.0
    m = np.repeat(standing_body(1), T, axis=0)
    ev = [Event("take-off", "General", 10 * 20 - 7, 10.0), Event("somersault", "", int(61.5 * 20) - 7, 61.5),
          Event("entry", "Left", int(round(119.95 * 20)) - 7, 119.95)]
    return write_c3d(path, m, LABELS, rate, subject="Athlete01", events=ev, first_frame=7)


def snapshot(root: Path) -> dict:
    """Every file under a store (except the lock) with its size: 'unchanged' means equal snapshots."""
    return {p.relative_to(root).as_posix(): p.stat().st_size for p in root.rglob("*")
            if p.is_file() and p.name != ".lock"}


def set_param(path: Path, group: str, name: str, value) -> None:
    """Overwrite the first value of a float/int16 parameter, or a text parameter's bytes (padded), in place."""
    data = bytearray(path.read_bytes())
    at, t, dims = params_index(bytes(data))[(group, name)]
    if t == 4:
        struct.pack_into("<f", data, at, float(value))
    elif t == 2:
        struct.pack_into("<h", data, at, int(value))
    elif t == -1:
        raw = value if isinstance(value, bytes) else str(value).encode()
        data[at:at + dims[0]] = raw[:dims[0]].ljust(dims[0], b" ")
    else:
        raise ValueError(f"parameter type {t}")
    path.write_bytes(bytes(data))


def set_header(path: Path, offset: int, fmt: str, value) -> None:
    """Overwrite one header field (offset in bytes, struct format) in place."""
    data = bytearray(path.read_bytes())
    struct.pack_into(fmt, data, offset, value)
    path.write_bytes(bytes(data))
