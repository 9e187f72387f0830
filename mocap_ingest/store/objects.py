"""Content-addressed, read-only file objects: objects/ab/cdef... holds the bytes whose sha256 is abcdef...

An object is written once (temp file in the store's tmp/, fsync, rename) and never modified; putting the
same bytes again is a no-op. A kill mid-put leaves at most a temp file, which `Store.open` removes.
"""
from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import stat
import tempfile
from pathlib import Path

__all__ = ["ObjectStore", "sha256_file"]

_CHUNK = 1 << 20


def sha256_file(path: str | Path) -> str:
    """Hex sha256 of a file's bytes (streamed)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(_CHUNK), b""):
            h.update(chunk)
    return h.hexdigest()


class ObjectStore:
    """Raw bytes by sha256 under `root` (the store's objects/ folder); temp files go to `tmp`."""

    def __init__(self, root: Path, tmp: Path):
        self.root = Path(root)
        self.tmp = Path(tmp)

    def path(self, sha256: str) -> Path:
        return self.root / sha256[:2] / sha256[2:]

    def has(self, sha256: str) -> bool:
        return self.path(sha256).is_file()

    def put(self, src: str | Path) -> tuple[str, bool]:
        """Copy `src` in (hashing while copying); returns (sha256, True if it was new)."""
        self.tmp.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix="obj.", suffix=".tmp", dir=self.tmp)
        tmp_path = Path(tmp)
        try:
            h = hashlib.sha256()
            with os.fdopen(fd, "wb") as out, open(src, "rb") as inp:
                for chunk in iter(lambda: inp.read(_CHUNK), b""):
                    h.update(chunk)
                    out.write(chunk)
                out.flush()
                os.fsync(out.fileno())
            sha = h.hexdigest()
            dest = self.path(sha)
            if dest.is_file():
                tmp_path.unlink()
                return sha, False
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.chmod(tmp_path, stat.S_IRUSR | stat.S_IRGRP | stat.S_IROTH)  # objects are never modified
            os.replace(tmp_path, dest)
            return sha, True
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                tmp_path.unlink()
            raise

    def verify(self, sha256: str) -> str | None:
        """None when the object exists and hashes to its name; else the problem in words."""
        p = self.path(sha256)
        if not p.is_file():
            return f"object {sha256[:12]} is missing ({p})"
        got = sha256_file(p)
        if got != sha256:
            return f"object {sha256[:12]} is damaged: its bytes hash to {got[:12]}"
        return None

    def all(self) -> list[str]:
        """Every object's sha256 found on disk."""
        if not self.root.is_dir():
            return []
        return sorted(d.name + f.name for d in self.root.iterdir() if d.is_dir() and len(d.name) == 2
                      for f in d.iterdir() if f.is_file())

    def copy_out(self, sha256: str, dest: str | Path) -> Path:
        shutil.copyfile(self.path(sha256), dest)
        return Path(dest)
