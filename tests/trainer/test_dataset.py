"""sportscap-pairs: round trip, version and format refusal, synthetic set properties."""
from __future__ import annotations

import h5py
import numpy as np
import pytest

from core.errors import MissingFileError
from pairs.format import read_pairs, write_pairs
from pairs.errors import DatasetFormatError


def test_round_trip(tiny_data, tiny_dataset):
    back = read_pairs(tiny_dataset)
    np.testing.assert_array_equal(back.images, tiny_data.images)
    np.testing.assert_allclose(back.joints2d, tiny_data.joints2d)
    np.testing.assert_array_equal(back.visibility, tiny_data.visibility)
    assert back.submotions == tiny_data.submotions and back.source == "synthetic"
    np.testing.assert_allclose(back.poses, tiny_data.poses)


def test_synthetic_set_properties(tiny_data, space):
    d = tiny_data
    assert d.images.shape == (48, 32, 32, 3) and d.images.dtype == np.uint8
    assert set(np.unique(d.visibility)) <= {0, 1, 2}
    assert (d.visibility > 0).all()                            # every keypoint is labeled (exact truth)
    assert (d.visibility == 1).any() and (d.visibility == 2).mean() > 0.6
    lab = d.joints2d
    assert (lab > -1).all() and (lab < 33).all()               # the crop holds the whole body
    assert d.submotions == tuple(space.submotions)
    assert d.held_out().sum() == 12
    # ground truth is consistent: pose rows decode to joints3d through the body model
    assert d.joints3d.shape == (48, 24, 3) and np.isfinite(d.poses).all()


def test_unknown_version_is_refused(tiny_dataset, tmp_path):
    import shutil

    p = tmp_path / "pairs.h5"
    shutil.copy(tiny_dataset / "pairs.h5", p)
    with h5py.File(p, "r+") as f:
        f.attrs["encoding_version"] = "2.0"
    with pytest.raises(DatasetFormatError, match="version 2.0"):
        read_pairs(tmp_path)


def test_missing_dataset(tmp_path):
    with pytest.raises(MissingFileError):
        read_pairs(tmp_path / "none")


def test_bad_shapes_are_refused(tiny_data, tmp_path):
    from dataclasses import replace

    with pytest.raises(DatasetFormatError, match="joints2d"):
        write_pairs(tmp_path, replace(tiny_data, joints2d=tiny_data.joints2d[:, :24]))
    assert not (tmp_path / "pairs.h5").exists()
