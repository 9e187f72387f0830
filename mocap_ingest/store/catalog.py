"""The store's SQLite catalog: schema (version in PRAGMA user_version) and connection settings.

Every change of the store is one transaction here, made after the files it refers to are in place, so
a kill at any moment leaves either the old catalog or the new one (SQLite's journal rolls back an
interrupted transaction on the next open), never rows that point at missing files.
"""
from __future__ import annotations

import sqlite3
from pathlib import Path

from core.errors import newer_version_error
from mocap_ingest.errors import StoreError, StoreVersionError

__all__ = ["CATALOG_VERSION", "connect"]

CATALOG_VERSION = 1

SCHEMA = """
CREATE TABLE IF NOT EXISTS sessions (
    session_id   TEXT PRIMARY KEY,
    date         TEXT,
    athlete      TEXT,
    sex          TEXT,
    sport        TEXT,
    marker_set   TEXT,
    up_axis      TEXT,
    manifest     TEXT,            -- the session.toml as JSON, NULL for ad-hoc sessions
    created_at   TEXT NOT NULL,
    updated_at   TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS files (
    sha256       TEXT PRIMARY KEY, -- content address: objects/ab/cdef...
    size         INTEGER NOT NULL,
    kind         TEXT NOT NULL,    -- c3d | annotation | manifest
    first_name   TEXT NOT NULL,    -- file name when first seen
    added_at     TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS trials (
    trial_id     TEXT PRIMARY KEY, -- "<session>/<trial name>[/<subject>]"
    session_id   TEXT NOT NULL REFERENCES sessions(session_id),
    name         TEXT NOT NULL,
    subject      TEXT,
    kind         TEXT NOT NULL,    -- static | motion
    created_at   TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS revisions (
    trial_id     TEXT NOT NULL REFERENCES trials(trial_id),
    revision     INTEGER NOT NULL, -- 1, 2, ...: a changed file under the same trial name
    sha256       TEXT NOT NULL REFERENCES files(sha256),
    source_path  TEXT NOT NULL,    -- where the file was read from
    array_path   TEXT NOT NULL,    -- relative to the store root
    frames       INTEGER NOT NULL,
    rate_hz      REAL NOT NULL,
    markers      INTEGER NOT NULL,
    missing      REAL NOT NULL,    -- share of missing marker samples
    annotation_sha256 TEXT REFERENCES files(sha256),
    summary      TEXT NOT NULL,    -- JSON: units, axis, events, unknown labels, warnings
    ingested_at  TEXT NOT NULL,
    PRIMARY KEY (trial_id, revision)
);
CREATE TABLE IF NOT EXISTS fits (
    fit_id       TEXT PRIMARY KEY,
    trial_id     TEXT NOT NULL REFERENCES trials(trial_id),
    revision     INTEGER NOT NULL,
    config_hash  TEXT NOT NULL,
    config       TEXT NOT NULL,    -- JSON
    summary      TEXT NOT NULL,    -- JSON
    body_model_digest TEXT NOT NULL,
    path         TEXT NOT NULL,    -- relative to the store root
    sha256       TEXT NOT NULL,    -- of the fit file
    created_at   TEXT NOT NULL,
    UNIQUE (trial_id, revision, config_hash)
);
CREATE TABLE IF NOT EXISTS prior_provenance (
    prior        TEXT NOT NULL,    -- name@version
    fit_id       TEXT NOT NULL REFERENCES fits(fit_id),
    detail       TEXT NOT NULL,    -- JSON
    created_at   TEXT NOT NULL,
    PRIMARY KEY (prior, fit_id)
);
CREATE INDEX IF NOT EXISTS revisions_sha ON revisions(sha256);
CREATE INDEX IF NOT EXISTS trials_session ON trials(session_id);
"""


def connect(path: Path, *, create: bool) -> sqlite3.Connection:
    """Open the catalog (creating the schema when `create`); StoreVersionError for a newer catalog."""
    if not path.exists() and not create:
        raise StoreError("no catalog (not a sportscap store?)", path=path)
    try:
        con = sqlite3.connect(str(path), timeout=30.0, isolation_level=None)  # explicit BEGIN/COMMIT
        con.row_factory = sqlite3.Row
        con.execute("PRAGMA foreign_keys = ON")
        con.execute("PRAGMA synchronous = FULL")
        version = con.execute("PRAGMA user_version").fetchone()[0]
    except sqlite3.DatabaseError as exc:
        raise StoreError(f"catalog is not readable ({exc})", path=path) from None
    if version > CATALOG_VERSION:
        con.close()
        raise newer_version_error("catalog", version, str(CATALOG_VERSION), path=path, cls=StoreVersionError)
    if version == 0:
        con.execute("BEGIN IMMEDIATE")
        for stmt in SCHEMA.split(";"):
            if stmt.strip():
                con.execute(stmt)
        con.execute(f"PRAGMA user_version = {CATALOG_VERSION}")
        con.execute("COMMIT")
    return con
