"""Registry: immutable publish, no-op republish, tampered pulls refused, concurrent publish, latest/deprecate."""
from __future__ import annotations

import multiprocessing as mp
from dataclasses import replace

import h5py
import pytest

import priors
from priors.artifact import file_sha256, write_artifact
from priors.errors import ArtifactIntegrityError, PriorNotFoundError, PublishConflictError
from priors.registry import Registry


@pytest.fixture
def files(built, tmp_path):
    a = write_artifact(built.artifact, tmp_path / "a.h5")
    b = write_artifact(replace(built.artifact, notes="a different build"), tmp_path / "b.h5")
    assert a.content_digest != b.content_digest
    return tmp_path / "a.h5", tmp_path / "b.h5"


def test_publish_is_immutable_and_idempotent(files, tmp_path):
    reg = Registry(tmp_path / "reg")
    first = reg.publish(files[0])
    assert first.status == "published" and file_sha256(first.path) == file_sha256(files[0])
    assert not first.path.stat().st_mode & 0o222  # read-only
    assert reg.publish(files[0]).status == "unchanged"
    with pytest.raises(PublishConflictError, match="already published with other content"):
        reg.publish(files[1])
    assert file_sha256(first.path) == file_sha256(files[0])
    assert [r.spec for r in reg.records()] == ["diving@1.0.0"]


def test_pull_checks_the_digest(files, tmp_path):
    reg = Registry(tmp_path / "reg")
    pub = reg.publish(files[0])
    out = reg.pull("diving@latest", tmp_path / "pulled")
    assert file_sha256(out) == pub.record.sha256
    assert priors.load("diving@1.0.0", registry=tmp_path / "reg").digest == pub.record.content_digest
    pub.path.chmod(0o644)
    with h5py.File(pub.path, "r+") as f:  # someone edits the published file in place
        f["spaces/entry/mean"][0] += 0.5
    with pytest.raises(ArtifactIntegrityError):
        reg.pull("diving@1.0.0", tmp_path / "again")
    with pytest.raises(ArtifactIntegrityError):
        priors.load("diving@1.0.0", registry=tmp_path / "reg")


def _publish(args):
    root, path = args
    try:
        return Registry(root).publish(path).status
    except PublishConflictError:
        return "conflict"


def test_concurrent_publish_has_exactly_one_winner(built, tmp_path):
    paths = []
    for i in range(4):
        p = tmp_path / f"c{i}.h5"
        write_artifact(replace(built.artifact, notes=f"build {i}"), p)
        paths.append(p)
    root = tmp_path / "reg"
    with mp.get_context("spawn").Pool(4) as pool:
        statuses = pool.map(_publish, [(root, p) for p in paths])
    assert sorted(statuses) == ["conflict"] * 3 + ["published"]
    winner = paths[statuses.index("published")]
    published = Registry(root).path("diving@1.0.0")
    assert file_sha256(published) == file_sha256(winner)
    priors.load(published)  # whole, readable, digest intact
    assert not [p for p in (root / "diving").iterdir() if p.name.endswith(".tmp")]


def test_latest_skips_deprecated_and_nothing_is_deleted(built, tmp_path):
    reg = Registry(tmp_path / "reg")
    for v in ("1.0.0", "1.2.0", "1.10.0"):
        p = tmp_path / f"{v}.h5"
        write_artifact(replace(built.artifact, version=v), p)
        reg.publish(p)
    assert reg.resolve("diving@latest").version == "1.10.0"  # semantic, not lexical
    reg.deprecate("diving@1.10.0", "bad labels")
    assert reg.resolve("diving@latest").version == "1.2.0"
    assert reg.resolve("diving@1.10.0").deprecated == "bad labels"
    assert len(reg.records()) == 3
    with pytest.raises(PriorNotFoundError, match="versions: 1.0.0, 1.2.0, 1.10.0"):
        reg.resolve("diving@2.0.0")
