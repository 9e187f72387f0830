"""What identifies a file's bytes: its sha256, computed while reading it once (streamed, any size)."""
from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from pathlib import Path

__all__ = ["sha256_file", "copy_hashed", "write_temp"]

_CHUNK = 1 << 20


def sha256_file(path: str | Path) -> str:
    """Hex sha256 of a file's bytes (streamed)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(_CHUNK), b""):
            h.update(chunk)
    return h.hexdigest()


def copy_hashed(src: str | Path, tmp_dir: str | Path, *, prefix: str, suffix: str) -> tuple[Path, str]:
    """Copy `src` to a new temp file in `tmp_dir` (fsynced), hashing as it goes: (temp path, hex sha256).
    The bytes are read once, so the hash is that of the bytes copied even if `src` changes meanwhile.
    On any error the temp file is removed."""
    h = hashlib.sha256()

    def copy(out) -> None:
        with open(src, "rb") as inp:
            for chunk in iter(lambda: inp.read(_CHUNK), b""):
                h.update(chunk)
                out.write(chunk)

    return write_temp(copy, tmp_dir, prefix=prefix, suffix=suffix), h.hexdigest()


def write_temp(write, tmp_dir: str | Path, *, prefix: str, suffix: str) -> Path:
    """A new temp file in `tmp_dir` filled by `write(binary_file)` (or with `write` itself when it is bytes),
    fsynced; on any error it is removed. The caller renames it into place."""
    fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=tmp_dir)
    try:
        with os.fdopen(fd, "wb") as out:
            if isinstance(write, (bytes, bytearray, memoryview)):
                out.write(write)
            else:
                write(out)
            out.flush()
            os.fsync(out.fileno())
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return Path(tmp)
