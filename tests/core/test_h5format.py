"""One way to stamp and check a file's type and version (core/h5format.py), one FormatVersionError.

Per HDF5 file type: the stamp is written in the spelling that type has always used (same names, values and
value types: the bytes do not change), reads back, and a newer version is refused as FormatVersionError
naming the file with an upgrade hint. The other versioned files (JSON, TOML, SQLite, npz, torch) refuse a
newer version the same way. Old spellings stay readable, so a format can move to STAMP later.
"""
from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import h5py
import numpy as np
import pytest

from core.errors import FormatVersionError, SportscapError
from core.h5format import LEGACY, STAMP, H5Format, check_stamp, major_version, read_stamp, write_stamp

REPO = Path(__file__).resolve().parents[2]
T, M = 20, 4
LABELS = tuple(f"M{k}" for k in range(M))


# ------------------------------------------------------------------------------------------ the helpers

def test_every_spelling_round_trips_and_is_read_by_every_format(tmp_path):
    with h5py.File(tmp_path / "a.h5", "w") as f:
        for i, keys in enumerate((STAMP, *LEGACY)):
            g = f.create_group(str(i))
            fmt = H5Format("sportscap.thing", 3, "thing", keys=keys, readable=(1, 2, 3))
            write_stamp(g.attrs, fmt)
            assert set(g.attrs) == set(keys)
            assert read_stamp(g.attrs, keys) == ("sportscap.thing", 3, keys)
            assert check_stamp(g.attrs, fmt, path="a.h5", format_error=SportscapError) == 3
            # a format spelled another way still reads this one (the way a respelling stays readable)
            other = H5Format("sportscap.thing", 3, "thing", keys=LEGACY[(i + 1) % len(LEGACY)], readable=(3,))
            assert check_stamp(g.attrs, other, path="a.h5", format_error=SportscapError) == 3


def test_check_stamp_says_what_is_wrong():
    fmt = H5Format("sportscap.thing", "1.2", "thing file", keys=("encoding_type", "encoding_version"),
                   readable=(1,), parse=major_version)
    ok = {"encoding_type": b"sportscap.thing", "encoding_version": b"1.7"}   # bytes as old h5py wrote them
    assert check_stamp(ok, fmt, path="x.h5", format_error=SportscapError) == 1
    with pytest.raises(SportscapError, match=r"^x.h5: not a thing file \(encoding_type 'other', expected"):
        check_stamp({**ok, "encoding_type": "other"}, fmt, path="x.h5", format_error=SportscapError)
    with pytest.raises(SportscapError, match="no encoding_type attribute"):
        check_stamp({}, fmt, path="x.h5", format_error=SportscapError)
    with pytest.raises(SportscapError, match="no readable encoding_version") as e:
        check_stamp({"encoding_type": "sportscap.thing"}, fmt, path="x.h5", format_error=SportscapError)
    assert not isinstance(e.value, FormatVersionError)
    with pytest.raises(FormatVersionError) as e:
        check_stamp({**ok, "encoding_version": "2.0"}, fmt, path="x.h5", format_error=SportscapError)
    assert str(e.value) == ("x.h5: thing file format version 2.0 is not supported: it is newer than this "
                            "sportscap, which reads 1.x (upgrade sportscap)")
    with pytest.raises(FormatVersionError) as e:  # older than any readable: no upgrade hint
        check_stamp({**ok, "encoding_version": "0.9"}, fmt, path="x.h5", format_error=SportscapError)
    assert e.value.hint is None and "version 0.9 is not supported: this sportscap reads 1.x" in str(e.value)


def test_the_old_files_in_tests_data_keep_their_stamps():
    from mocap_ingest.store.arrays import TRIAL_FORMAT
    from priors.artifact import ARTIFACT_FORMAT

    for name, fmt, version in (("mocap_ingest/trial_v1.h5", TRIAL_FORMAT, 1),
                               ("priors/toy_diving_v1.h5", ARTIFACT_FORMAT, 1)):
        path = REPO / "tests" / "data" / name
        with h5py.File(path, "r") as f:
            assert check_stamp(f.attrs, fmt, path=path, format_error=SportscapError) == version


# ------------------------------------------------------------------------------------------ HDF5 file types

def _trial():
    from mocap_ingest.trial import Trial

    rng = np.random.default_rng(0)
    return Trial(source="<test>", subject="S", rate_hz=100.0, first_frame=0, labels=LABELS, raw_labels=LABELS,
                 markers=rng.normal(size=(T, M, 3)), missing=np.zeros((T, M), bool), residuals=np.zeros((T, M)),
                 unlabeled=np.zeros((T, 0, 3)), unlabeled_labels=())


def _write_trial(path):
    from mocap_ingest.store.arrays import write_trial_h5

    return write_trial_h5(path, _trial())


def _read_trial(path):
    from mocap_ingest.store.arrays import read_trial_h5

    return read_trial_h5(path)


def _write_fit(path):
    from fit import write_fit
    from fit.result import Fit

    rng = np.random.default_rng(1)
    fit = Fit(trial_id="s/t", subject=None, rate_hz=100.0, betas=np.zeros(4), poses=rng.normal(size=(T, 24, 3)),
              trans=np.zeros((T, 3)), frame_valid=np.ones(T, bool), marker_labels=LABELS,
              marker_residual_mm=np.zeros((T, M)), outlier=np.zeros((T, M), bool), marker_anchors=np.arange(M),
              marker_points=np.zeros((M, 3)), marker_drift_mm=np.zeros(M), layout_vertex_ids=np.arange(M),
              layout_name="toy", body_model_id="toy", body_model_digest="sha256:00")
    return write_fit(path, fit)


def _read_fit(path):
    from fit import read_fit

    return read_fit(path)


def _artifact():
    from priors.artifact import PriorArtifact, Subspace

    D = 6
    sp = Subspace("general", np.zeros(D), np.eye(D)[:2], np.array([2.0, 1.0]), np.array([0.7, 1.3]), n_frames=10)
    return PriorArtifact(name="t", version="1.0.0", representation="joints3d", units="m", spaces={"general": sp})


def _write_prior(path):
    from priors.artifact import write_artifact

    write_artifact(_artifact(), path)
    return path


def _read_prior(path):
    from priors.artifact import read_artifact

    return read_artifact(path)


def _read_prior_unverified(path):  # a changed space group stamp also changes the digest: look past it
    from priors.artifact import read_artifact

    return read_artifact(path, verify=False)


def _write_pairs(path):
    from pairs.format import PairedData, write_pairs

    N = 3
    data = PairedData(images=np.zeros((N, 8, 8, 3), np.uint8), joints2d=np.zeros((N, 25, 2)),
                      visibility=np.zeros((N, 25), np.uint8), bbox=np.zeros((N, 4)), submotion=np.zeros(N, np.int16),
                      submotions=("a",))
    return write_pairs(path, data)


def _read_pairs(path):
    from pairs.format import read_pairs

    return read_pairs(path)


def _domain(name):
    import mocap_ingest.errors
    import fit.fit_io
    import pairs.errors
    import priors.errors
    import trainer.errors

    for mod in (mocap_ingest.errors, fit.fit_io, priors.errors, trainer.errors, pairs.errors):
        if hasattr(mod, name):
            return getattr(mod, name)
    raise AssertionError(name)


# name, writer, reader, group holding the stamp, (type key, type), (version key, version, h5 kind), newer
# version, the domain error (old `except`s keep working)
H5_TYPES = [
    ("trial", _write_trial, _read_trial, "/", ("encoding-type", "sportscap.trial"),
     ("encoding-version", "1", "str"), "99", "StoreVersionError"),
    ("fit", _write_fit, _read_fit, "/", ("encoding", "sportscap.fit"), ("version", 1, "int"), 99, "FitVersionError"),
    ("prior", _write_prior, _read_prior, "/", ("format", "sportscap.prior"), ("schema_version", 2, "int"), 99,
     "ArtifactVersionError"),
    ("prior space group", _write_prior, _read_prior_unverified, "/spaces/general",
     ("encoding_type", "sportscap.pca_space"), ("encoding_version", "2", "str"), "3", "ArtifactVersionError"),
    ("pairs", _write_pairs, _read_pairs, "/", ("encoding_type", "sportscap-pairs"),
     ("encoding_version", "1.0", "str"), "2.0", "DatasetVersionError"),
]


def _kind(attrs, key) -> str:
    dtype = attrs.get_id(key).dtype
    if h5py.check_string_dtype(dtype) is not None:
        return "str"
    assert dtype == np.int64, dtype
    return "int"


@pytest.mark.parametrize("name, write, read, where, type_, version, newer, error", H5_TYPES,
                         ids=[t[0] for t in H5_TYPES])
def test_stamp_round_trips_and_a_newer_version_is_refused(tmp_path, name, write, read, where, type_, version,
                                                          newer, error):
    path = Path(write(tmp_path / "file.h5"))
    with h5py.File(path, "r") as f:
        attrs = f[where].attrs
        assert attrs[type_[0]] == type_[1] and attrs[version[0]] == version[1]
        assert _kind(attrs, type_[0]) == "str" and _kind(attrs, version[0]) == version[2]
    read(path)
    with h5py.File(path, "a") as f:
        f[where].attrs[version[0]] = newer
    with pytest.raises(FormatVersionError) as e:
        read(path)
    err = e.value
    assert isinstance(err, _domain(error))
    assert err.path == path and str(err).startswith(f"{path}: ") and len(str(err).splitlines()) == 1
    assert f"version {newer} is not supported: it is newer" in str(err) and str(err).endswith("(upgrade sportscap)")


def test_calibration_cache_stamp_round_trips_and_a_newer_one_is_a_cache_miss(tmp_path):
    from fit.calibrate import SubjectCalibration
    from fit.pipeline import read_calibration, write_calibration

    cal = SubjectCalibration(betas=np.zeros(4), labels=LABELS, anchors=np.arange(M), points=np.zeros((M, 3)),
                             layout_vertex_ids=np.arange(M), skin_m=np.full(M, 0.0095), drift_m=np.zeros(M),
                             frames=((0, 1),), residual_mm=1.0, seconds=0.5)
    path = tmp_path / "calib.h5"
    write_calibration(path, cal)
    with h5py.File(path, "r") as f:
        assert f.attrs["encoding"] == "sportscap.fit-calibration" and f.attrs["version"] == 1
        assert _kind(f.attrs, "version") == "int"
    assert read_calibration(path).labels == LABELS
    with h5py.File(path, "a") as f:
        f.attrs["version"] = 2
    assert read_calibration(path) is None   # calibrate again, never fail a fit on a cache file


def test_one_pairs_writer_stamps_the_format():
    """The capture export and train-synth both write through pairs.format (one stamp, one home)."""
    import pairs.export
    import pairs.format

    assert not hasattr(pairs.export, "PAIRS_FORMAT") and pairs.format.PAIRS_FORMAT.kind == "sportscap-pairs"


def test_a_fit_file_with_a_garbage_version_is_a_format_error_not_a_traceback(tmp_path):
    from fit import FitFormatError

    path = _write_fit(tmp_path / "fit.h5")
    with h5py.File(path, "a") as f:
        f.attrs["version"] = "one"
    with pytest.raises(FitFormatError, match="no readable version"):
        _read_fit(path)


# ------------------------------------------------------------------------------------------ other versioned files

def _store_json(tmp_path):
    from mocap_ingest.store import Store

    Store.open(tmp_path / "s").close()
    (tmp_path / "s" / "store.json").write_text(json.dumps({"format": "sportscap.store", "version": 99}))
    return tmp_path / "s", lambda: Store.open(tmp_path / "s"), "StoreVersionError"


def _catalog(tmp_path):
    from mocap_ingest.store import Store

    Store.open(tmp_path / "s").close()
    con = sqlite3.connect(tmp_path / "s" / "catalog.sqlite")
    con.execute("PRAGMA user_version = 99")
    con.close()
    return tmp_path / "s" / "catalog.sqlite", lambda: Store.open(tmp_path / "s"), "StoreVersionError"


def _manifest(tmp_path):
    from mocap_ingest.manifest import read_manifest

    p = tmp_path / "session.toml"
    p.write_text('format = "sportscap.session"\nversion = 7\n')
    return p, lambda: read_manifest(p), "ManifestVersionError"


def _layout(tmp_path):
    from body.markers import load_layout

    p = tmp_path / "layout.json"
    p.write_text(json.dumps({"format": "sportscap-marker-layout", "version": 99}))
    return p, lambda: load_layout(p), "LayoutVersionError"


def _camera(tmp_path):
    from capture.calibration import CameraModel

    p = tmp_path / "camera.json"
    p.write_text(json.dumps({"format": "sportscap.camera", "version": 99}))
    return p, lambda: CameraModel.load(p), "CameraFileVersionError"


def _sync_log(tmp_path):
    from capture.synclog import LOG_FORMAT, read_records

    p = tmp_path / "sync.jsonl"
    p.write_text(json.dumps({"t": 0.0, "format": LOG_FORMAT, "version": 99}) + "\n")
    return p, lambda: read_records(p), "SyncLogVersionError"


def _checkpoint(tmp_path):
    import torch

    from trainer.checkpoint import FORMAT, load_checkpoint

    p = tmp_path / "last.pt"
    torch.save({"format": FORMAT, "format_version": 99}, p)
    return p, lambda: load_checkpoint(p), "CheckpointVersionError"


def _truth(tmp_path):
    from simulate.session import TRUTH_FORMAT, load_truth

    p = tmp_path / "t.truth.npz"
    np.savez(p, format=np.array(TRUTH_FORMAT), version=np.array(99))
    return p, lambda: load_truth(p), "FormatVersionError"


def _error_class(name):
    import body.markers.layouts
    import capture.errors
    import core.errors
    import mocap_ingest.errors
    import pairs.errors
    import trainer.errors

    for mod in (core.errors, mocap_ingest.errors, body.markers.layouts, capture.errors, trainer.errors, pairs.errors):
        if hasattr(mod, name):
            return getattr(mod, name)
    raise AssertionError(name)


OTHER = [_store_json, _catalog, _manifest, _layout, _camera, _sync_log, _checkpoint, _truth]


@pytest.mark.parametrize("make", OTHER, ids=[m.__name__.strip("_") for m in OTHER])
def test_every_newer_version_is_one_refusal(tmp_path, make):
    path, read, error = make(tmp_path)
    with pytest.raises(FormatVersionError) as e:
        read()
    err = e.value
    assert type(err) is _error_class(error)
    assert err.path == path and len(str(err).splitlines()) == 1
    assert " is not supported: it is newer than this sportscap, which reads 1 (upgrade sportscap)" in str(err)


def test_a_newer_manifest_is_still_a_usage_error():
    from mocap_ingest.errors import ManifestError, ManifestVersionError

    assert issubclass(ManifestVersionError, ManifestError) and ManifestVersionError.exit_code == 2
