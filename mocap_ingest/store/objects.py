"""Content-addressed, read-only file objects: objects/ab/cdef... holds the bytes whose sha256 is abcdef...

An object is written once by the store (copied into its tmp/ while hashing, fsync, rename) and never
modified; storing the same bytes again is a no-op. A kill mid-copy leaves at most a temp file, which
`Store.open` removes.
"""
from __future__ import annotations

import shutil
from pathlib import Path

from core.identity import sha256_file

__all__ = ["ObjectStore"]


class ObjectStore:
    """Raw bytes by sha256 under `root` (the store's objects/ folder)."""

    def __init__(self, root: Path):
        self.root = Path(root)

    def path(self, sha256: str) -> Path:
        return self.root / sha256[:2] / sha256[2:]

    def has(self, sha256: str) -> bool:
        return self.path(sha256).is_file()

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
