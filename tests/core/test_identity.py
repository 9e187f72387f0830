"""The one file hash (core/identity.py), the one timestamp (core/timestamps.py) and the one slug (core/paths.py),
and the store's use of them."""
from __future__ import annotations

import hashlib
import os
import re
import sqlite3

import numpy as np
import pytest

from core.identity import copy_hashed, sha256_file
from core.paths import slug
from core.timestamps import utc_now

Z = re.compile(r"^\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}Z$")


def test_sha256_file_streams_every_chunk(tmp_path):
    data = os.urandom((1 << 20) * 2 + 123)  # more than two read chunks
    (tmp_path / "a").write_bytes(data)
    (tmp_path / "empty").write_bytes(b"")
    assert sha256_file(tmp_path / "a") == hashlib.sha256(data).hexdigest()
    assert sha256_file(str(tmp_path / "empty")) == hashlib.sha256(b"").hexdigest()


def test_copy_hashed_copies_the_bytes_it_hashes_and_leaves_nothing_on_failure(tmp_path):
    data = os.urandom((1 << 20) + 7)
    (tmp_path / "src.c3d").write_bytes(data)
    (tmp_path / "tmp").mkdir()
    copy, sha = copy_hashed(tmp_path / "src.c3d", tmp_path / "tmp", prefix="stage.", suffix=".c3d")
    assert copy.parent == tmp_path / "tmp" and copy.name.startswith("stage.") and copy.suffix == ".c3d"
    assert copy.read_bytes() == data and sha == hashlib.sha256(data).hexdigest()
    with pytest.raises(FileNotFoundError):
        copy_hashed(tmp_path / "missing", tmp_path / "tmp", prefix="stage.", suffix=".c3d")
    assert list((tmp_path / "tmp").iterdir()) == [copy]


def test_slug_and_its_fallback():
    assert slug("Athlete 01 / dive#3") == "Athlete-01-dive-3"
    assert slug("..a b..") == "a-b" and slug("keep_this.c3d-x") == "keep_this.c3d-x"
    assert slug("///") == "x" and slug("", "trial") == "trial" and slug("---", "session") == "session"


def test_utc_now_is_whole_seconds_with_z():
    assert Z.match(utc_now())


def test_store_rows_are_stamped_with_utc_z(tmp_path):
    from mocap_ingest.c3d_write import write_c3d
    from mocap_ingest.store import Store

    rng = np.random.default_rng(0)
    markers = np.zeros((30, 4, 3))
    markers[:, :, 1] = [1.7, 1.5, 1.0, 0.05]                     # a standing person's heights, Y up
    markers += rng.normal(0, 0.005, markers.shape)
    src = write_c3d(tmp_path / "walk 1.c3d", markers, ["LFHD", "C7", "LASI", "LHEE"], 100.0)
    with Store.open(tmp_path / "store") as st:
        rec = st.ingest_file(src, session_id="S").trials[0]
        assert rec.trial_id == "S/walk-1"                        # the slugged file stem
    con = sqlite3.connect(tmp_path / "store" / "catalog.sqlite")
    stamps = [*con.execute("SELECT created_at, updated_at FROM sessions").fetchone(),
              *con.execute("SELECT added_at FROM files").fetchone(),
              *con.execute("SELECT created_at FROM trials").fetchone(),
              *con.execute("SELECT ingested_at FROM revisions").fetchone()]
    con.close()
    assert stamps and all(Z.match(s) for s in stamps), stamps
