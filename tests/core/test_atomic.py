"""Atomic writes: all or nothing, and exactly one winner when two writers race for one name."""
from __future__ import annotations

import threading

import pytest

from core.atomic import atomic_path, atomic_write, atomic_write_bytes


def test_replaces_whole_file(tmp_path):
    target = tmp_path / "a.bin"
    atomic_write_bytes(target, b"old")
    atomic_write_bytes(target, b"new contents")
    assert target.read_bytes() == b"new contents"
    assert [p.name for p in tmp_path.iterdir()] == ["a.bin"]  # no temp files left


def test_exception_leaves_target_untouched(tmp_path):
    target = tmp_path / "a.bin"
    atomic_write_bytes(target, b"old")
    with pytest.raises(RuntimeError):
        with atomic_write(target) as fh:
            fh.write(b"half")
            raise RuntimeError("killed mid-write")
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.bin"]


def test_no_overwrite_refuses_existing(tmp_path):
    target = tmp_path / "a.bin"
    atomic_write_bytes(target, b"first", overwrite=False)
    with pytest.raises(FileExistsError):
        atomic_write_bytes(target, b"second", overwrite=False)
    assert target.read_bytes() == b"first"


def test_racing_writers_have_one_winner(tmp_path):
    target = tmp_path / "v.bin"
    results: list[str] = []
    barrier = threading.Barrier(8)

    def write(i: int) -> None:
        barrier.wait()
        try:
            atomic_write_bytes(target, f"writer {i}".encode() * 1000, overwrite=False)
            results.append("won")
        except FileExistsError:
            results.append("lost")

    threads = [threading.Thread(target=write, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results.count("won") == 1
    data = target.read_bytes()
    assert data == data[: len(data) // 1000] * 1000  # one writer's bytes, not a mix


def test_atomic_path_for_libraries_that_write_by_name(tmp_path):
    target = tmp_path / "x.txt"
    with atomic_path(target) as tmp:
        tmp.write_text("hello")
        assert not target.exists()
    assert target.read_text() == "hello"


def test_written_files_get_normal_permissions(tmp_path):
    import os

    mask = os.umask(0o022)
    os.umask(mask)
    target = atomic_write_bytes(tmp_path / "p.bin", b"x")
    assert (target.stat().st_mode & 0o777) == (0o666 & ~mask)
