"""Artifact files: round trip, deterministic digest, tampering, schema dispatch, the schema-1 sample."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest

import priors
from priors.artifact import SCHEMA_VERSION, compute_digest, read_artifact, write_artifact
from priors.errors import ArtifactFormatError, ArtifactIntegrityError, ArtifactVersionError

SAMPLES = Path(__file__).resolve().parents[1] / "data" / "priors"


def test_round_trip_and_plain_h5py_layout(built, tmp_path):
    art = write_artifact(built.artifact, tmp_path / "d.h5")
    back = read_artifact(tmp_path / "d.h5")
    assert back.content_digest == art.content_digest and back.schema_version == SCHEMA_VERSION
    for m, sp in art.spaces.items():
        np.testing.assert_array_equal(back.spaces[m].components, sp.components)
        np.testing.assert_array_equal(back.spaces[m].eigenvalues, sp.eigenvalues)
    assert back.evaluation == art.evaluation and back.taxonomy_version == "1.1.0"
    assert [s["trial_id"] for s in back.sources] == [s["trial_id"] for s in art.sources]
    with h5py.File(tmp_path / "d.h5") as f:  # readable without sportscap
        g = f["spaces/somersault"]
        assert g["components"].attrs["shape"] == "(K, D)" and g["mean"].attrs["units"] == "rad"
        assert g["components"].shape == (g.attrs["n_components"], 69)
        assert f.attrs["schema_version"] == SCHEMA_VERSION


def test_same_data_gives_same_digest(built, tmp_path):
    a = write_artifact(built.artifact, tmp_path / "a.h5")
    b = write_artifact(replace(built.artifact, created_utc="2030-05-05T00:00:00Z"), tmp_path / "b.h5")
    assert a.content_digest == b.content_digest
    c = write_artifact(replace(built.artifact, notes="other"), tmp_path / "c.h5")
    assert c.content_digest != a.content_digest


def test_tampering_is_refused(built, tmp_path):
    path = tmp_path / "t.h5"
    write_artifact(built.artifact, path)
    with h5py.File(path, "r+") as f:
        f["spaces/twist/mean"][3] += 1e-9
    with pytest.raises(ArtifactIntegrityError, match="digest mismatch"):
        priors.load(path)


def test_unknown_schema_is_refused_with_upgrade_hint(built, tmp_path):
    path = tmp_path / "future.h5"
    write_artifact(built.artifact, path)
    with h5py.File(path, "r+") as f:
        f.attrs["schema_version"] = 99
        f.attrs["content_digest"] = compute_digest(f)
    with pytest.raises(ArtifactVersionError, match="schema version 99.*upgrade sportscap"):
        read_artifact(path)
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    with pytest.raises(ArtifactFormatError, match="not an HDF5 file"):
        read_artifact(tmp_path / "junk.h5")


def test_schema_1_sample_is_read():
    space = priors.load(SAMPLES / "toy_diving_v1.h5")
    assert space.artifact.schema_version == 1 and space.submotions == ("somersault",)
    assert space.components("general").shape == (4, 69)
    np.testing.assert_allclose(space.components("general") @ space.components("general").T, np.eye(4), atol=1e-12)
    w = space.prior_weights("general")
    assert np.all(np.diff(w) >= 0) and np.isclose(w.mean(), 1.0)
    assert np.isnan(space.space("general").total_variance)


def test_schema_1_digest_is_checked_too(tmp_path):
    import shutil

    copy = tmp_path / "v1.h5"
    shutil.copy(SAMPLES / "toy_diving_v1.h5", copy)
    with h5py.File(copy, "r+") as f:
        f["somersault/variances"][0] *= 2
    with pytest.raises(ArtifactIntegrityError):
        priors.load(copy)
