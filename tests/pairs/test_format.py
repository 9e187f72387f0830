"""sportscap-pairs (pairs.format, the one writer/reader/validation): round trip, extras, version and format
refusal."""
from __future__ import annotations

import json
from dataclasses import replace

import h5py
import numpy as np
import pytest

from core.errors import MissingFileError
from pairs.format import read_pairs, write_pairs
from pairs.errors import DatasetFormatError


def test_round_trip(pairs_data, tmp_path):
    back = read_pairs(write_pairs(tmp_path / "ds", pairs_data).parent)
    for name in ("images", "joints2d", "visibility", "bbox", "submotion", "poses", "betas", "joints3d", "split"):
        np.testing.assert_array_equal(getattr(back, name), getattr(pairs_data, name), err_msg=name)
    assert back.submotions == ("run", "jump") and back.source == "test" and back.meta == {"k": 1}


def test_the_writer_casts_to_the_format_dtypes(pairs_data, tmp_path):
    wide = replace(pairs_data, joints2d=pairs_data.joints2d.astype(np.float64), submotion=pairs_data.submotion.astype(np.int64),
                   visibility=pairs_data.visibility.astype(np.int64), poses=pairs_data.poses.astype(np.float64))
    with h5py.File(write_pairs(tmp_path, wide), "r") as f:
        assert [f[k].dtype for k in ("joints2d", "visibility", "submotion", "poses", "split")] == \
            [np.float32, np.uint8, np.int16, np.float32, np.uint8]


def test_extras_and_attrs_are_written_beside_the_format(pairs_data, tmp_path):
    n = len(pairs_data)
    extras = {"video_frame": np.arange(n, dtype=np.int64), "mocap_frame": np.linspace(0, 1, n)}
    path = write_pairs(tmp_path, pairs_data, extras=extras, attrs={"body25_names": json.dumps(["Nose"])})
    with h5py.File(path, "r") as f:
        assert set(f.attrs) == {"encoding_type", "encoding_version", "joint_format", "submotions", "source", "meta",
                                "body25_names"} and f.attrs["body25_names"] == '["Nose"]'
        assert set(f) == {"images", "joints2d", "visibility", "bbox", "submotion", "poses", "betas", "joints3d", "split",
                          "video_frame", "mocap_frame"}
        assert f["video_frame"].dtype == np.int64 and f["mocap_frame"].dtype == np.float64  # kept as given
    back = read_pairs(path)                                        # the reader ignores what it does not know
    np.testing.assert_array_equal(back.images, pairs_data.images)


@pytest.mark.parametrize("extras, attrs, match", [
    ({"joints2d": np.zeros(10)}, None, "replace"),
    (None, {"meta": "{}"}, "replace"),
    ({"video_frame": np.zeros(3)}, None, "one row per frame"),
])
def test_extras_cannot_replace_or_misalign_the_format(pairs_data, tmp_path, extras, attrs, match):
    with pytest.raises(ValueError, match=match):
        write_pairs(tmp_path, pairs_data, extras=extras, attrs=attrs)
    assert not (tmp_path / "pairs.h5").exists()


def test_unknown_version_is_refused(pairs_data, tmp_path):
    p = write_pairs(tmp_path, pairs_data)
    with h5py.File(p, "r+") as f:
        f.attrs["encoding_version"] = "2.0"
    with pytest.raises(DatasetFormatError, match="version 2.0"):
        read_pairs(tmp_path)


def test_missing_dataset(tmp_path):
    with pytest.raises(MissingFileError):
        read_pairs(tmp_path / "none")


def test_bad_shapes_are_refused(pairs_data, tmp_path):
    with pytest.raises(DatasetFormatError, match="joints2d"):
        write_pairs(tmp_path, replace(pairs_data, joints2d=pairs_data.joints2d[:, :24]))
    assert not (tmp_path / "pairs.h5").exists()


def test_submotion_out_of_range_is_refused(pairs_data, tmp_path):
    with pytest.raises(DatasetFormatError, match="submotion indices"):
        write_pairs(tmp_path, replace(pairs_data, submotion=np.full(len(pairs_data), 2, np.int16)))
    assert not (tmp_path / "pairs.h5").exists()
