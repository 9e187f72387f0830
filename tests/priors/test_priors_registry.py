"""Registry: immutable publish, no-op republish, tampered pulls refused, concurrent publish, latest/deprecate."""
from __future__ import annotations

import multiprocessing as mp
from dataclasses import replace

import h5py
import pytest

import priors
from core.identity import sha256_file
from priors.artifact import write_artifact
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
    assert first.status == "published" and sha256_file(first.path) == sha256_file(files[0])
    assert not first.path.stat().st_mode & 0o222  # read-only
    assert reg.publish(files[0]).status == "unchanged"
    with pytest.raises(PublishConflictError, match="already published with other content"):
        reg.publish(files[1])
    assert sha256_file(first.path) == sha256_file(files[0])
    assert [r.spec for r in reg.records()] == ["diving@1.0.0"]


def test_pull_checks_the_digest(files, tmp_path):
    reg = Registry(tmp_path / "reg")
    pub = reg.publish(files[0])
    out = reg.pull("diving@latest", tmp_path / "pulled")
    assert sha256_file(out) == pub.record.sha256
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
    assert sha256_file(published) == sha256_file(winner)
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


# ------------------------------------------------------------------------------------------ damaged registries

DAMAGED_RECORDS = {
    "truncated": lambda text: text[: len(text) // 2],
    "not-utf8": lambda text: "\udcff".encode("utf-8", "surrogateescape").decode("latin-1") + text,
    "not-an-object": lambda text: "[1, 2]",
    "size-is-text": lambda text: text.replace('"size": ', '"size": "x", "was": '),
    "missing-sha": lambda text: "\n".join(l for l in text.splitlines() if '"sha256"' not in l),
    "version-not-semver": lambda text: text.replace('"version": "1.0.0"', '"version": "one"'),
    "deep-nesting": lambda text: "[" * 100_000,
}


@pytest.fixture
def three(built, tmp_path):
    """A registry with a@1.0.0, a@1.1.0 and b@1.0.0."""
    reg = Registry(tmp_path / "reg")
    for name, version in (("a", "1.0.0"), ("a", "1.1.0"), ("b", "1.0.0")):
        p = tmp_path / f"{name}{version}.h5"
        write_artifact(replace(built.artifact, name=name, version=version), p)
        reg.publish(p)
    return reg


@pytest.mark.parametrize("damage", sorted(DAMAGED_RECORDS))
def test_a_damaged_record_hides_only_itself(three, tmp_path, capsys, damage):
    import cli

    rec = three.root / "b" / "b@1.0.0.json"
    text = rec.read_text()
    rec.chmod(0o644)
    rec.write_bytes(DAMAGED_RECORDS[damage](text).encode("latin-1"))
    reg = str(three.root)
    code = cli.main(["priors", "list", "--registry", reg])
    out = capsys.readouterr()
    assert code == 0 and [line.split()[0] for line in out.out.splitlines()] == ["prior", "a@1.0.0", "a@1.1.0"]
    assert str(rec) in out.err and "damaged registry record" in out.err and len(out.err.strip().splitlines()) == 1
    for args in (["show", "a@latest"], ["pull", "a@1.0.0", "--to", str(tmp_path / "p")]):
        assert cli.main(["priors", *args, "--registry", reg]) == 0, capsys.readouterr().err
    assert priors.load("a@latest", registry=three.root).version == "1.1.0"
    capsys.readouterr()
    for spec in ("b@1.0.0", "b@latest"):
        code = cli.main(["priors", "show", spec, "--registry", reg])
        err = capsys.readouterr().err
        assert code == 1 and str(rec) in err and "damaged registry record" in err, err
        assert len(err.strip().splitlines()) == 1


def test_latest_is_refused_only_when_the_damaged_record_could_be_it(three):
    from priors.errors import RegistryRecordError

    old = three.root / "a" / "a@1.0.0.json"
    old.chmod(0o644)
    old.write_text("{")
    assert three.resolve("a@latest").version == "1.1.0"  # the damaged 1.0.0 cannot be the latest
    with pytest.raises(RegistryRecordError, match="a@1.0.0.json: damaged registry record"):
        three.resolve("a@1.0.0")
    new = three.root / "a" / "a@1.1.0.json"
    new.chmod(0o644)
    new.write_text('{"name": "a"}')
    with pytest.raises(RegistryRecordError, match=r"a@1.1.0.json: damaged registry record \(missing .*a@latest is unknown"):
        three.resolve("a@latest")
    dep = three.root / "b" / "b@1.0.0.deprecated.json"
    dep.write_text("not json")
    with pytest.raises(RegistryRecordError, match="b@1.0.0.json: damaged registry record: not valid JSON"):
        three.resolve("b@1.0.0")


def test_verify_says_when_bytes_differ_from_the_published_file(files, tmp_path, capsys):
    """Same content digest (created_utc is not covered), other bytes: not the published file, exit 1."""
    import cli

    from priors.artifact import read_artifact

    reg = Registry(tmp_path / "reg")
    reg.publish(files[0])
    other = tmp_path / "other.h5"
    write_artifact(replace(read_artifact(files[0]), created_utc="2031-01-01T00:00:00Z"), other)
    assert read_artifact(other).content_digest == read_artifact(files[0]).content_digest
    assert sha256_file(other) != sha256_file(files[0])
    code = cli.main(["priors", "verify", str(other), "--registry", str(reg.root)])
    out = capsys.readouterr()
    assert code == 1 and out.out == "" and len(out.err.strip().splitlines()) == 1
    assert "bytes differ from the published diving@1.0.0" in out.err and "the same content digest" in out.err
    assert "matches" not in out.err
    code = cli.main(["priors", "verify", str(files[0]), "--registry", str(reg.root)])
    assert code == 0 and "same bytes as the published one" in capsys.readouterr().out


def test_leftovers_of_killed_writers_are_cleaned(files, tmp_path):
    """kill -9 between writing and publishing leaves files in .incoming (and atomic .tmp files); the next
    publish removes those older than STALE_AFTER_S and leaves a concurrent writer's fresh ones alone."""
    import os
    import time

    from priors.registry import STALE_AFTER_S

    reg = Registry(tmp_path / "reg")
    reg.publish(files[0])
    incoming = reg.root / ".incoming"
    incoming.mkdir(exist_ok=True)
    old = time.time() - STALE_AFTER_S - 60
    stale = [incoming / "diving@1.0.0.dead.h5", incoming / ".diving@1.0.0.dead.h5.x1.tmp",
             reg.root / "diving" / ".diving@1.1.0.h5.x2.tmp"]
    fresh = incoming / "diving@1.2.0.busy.h5"
    for p in stale + [fresh]:
        p.write_bytes(b"partial")
    for p in stale:
        os.utime(p, (old, old))
    path = reg.incoming_path("diving", "1.1.0")
    write_artifact(replace(priors.read_artifact(files[0]), version="1.1.0"), path)
    reg.publish(path)
    path.unlink()
    assert [p for p in stale if p.exists()] == [] and fresh.exists()
    assert reg.resolve("diving@latest").version == "1.1.0"


def test_registry_that_is_a_file_is_refused(tmp_path, capsys):
    import cli

    f = tmp_path / "reg"
    f.write_text("")
    for args in (["list"], ["show", "x@latest"], ["deprecate", "x@1.0.0", "--reason", "r"]):
        code = cli.main(["priors", *args, "--registry", str(f)])
        err = capsys.readouterr().err
        assert code == 2 and f"registry {f} is a file, not a folder" in err and len(err.strip().splitlines()) == 1
