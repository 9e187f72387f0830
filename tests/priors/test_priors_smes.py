"""SMES v1.0 interop: import -> artifact file -> export reproduces the released files byte for byte."""
from __future__ import annotations

import numpy as np
import pytest

import priors
from priors.artifact import write_artifact
from priors.errors import ArtifactFormatError, PriorError
from priors.registry import Registry
from priors.smes import read_smes, smes_text, write_smes

FILES = ["diving_smpl_pose_pca.json", "boxing_smpl_pose_pca.json", "gym_2d_pose_pca.json"]


@pytest.mark.parametrize("name", FILES)
def test_round_trip_is_byte_identical(smes_dir, tmp_path, name):
    src = smes_dir / name
    art = read_smes(src, name="x", version="1.0.0")
    write_artifact(art, tmp_path / "x.h5")
    back = priors.load(tmp_path / "x.h5").artifact
    assert back.spaces["general"].eigenvalue_kind == "scatter" and back.origin == "smes-import"
    out = write_smes(back, tmp_path / name)
    assert out.read_bytes() == src.read_bytes()


def test_diving_decodes_to_valid_poses(smes_dir):
    space = priors.load(smes_dir / "diving_smpl_pose_pca.json")
    assert space.digest.startswith("sha256:") and priors.load(smes_dir / "diving_smpl_pose_pca.json").digest == space.digest
    assert space.representation == "smpl_body" and space.dim == 69 and space.submotions == ()
    K = space.num_components("general")
    rng = np.random.default_rng(0)
    alpha = rng.uniform(-1, 1, (100, K))
    theta = space.decode(alpha, "general")
    assert theta.shape == (100, 69) and np.all(np.isfinite(theta))
    angles = np.linalg.norm(theta.reshape(100, 23, 3), axis=-1)
    assert angles.max() < 2 * np.pi
    np.testing.assert_allclose(space.encode(theta, "general"), alpha, atol=1e-9)
    w = space.prior_weights("general")
    assert np.all(np.diff(w) >= -1e-12) and np.isclose(w.mean(), 1.0)
    with pytest.raises(PriorError, match="unnormalized scatter"):
        space.sample("general", 3)


def test_import_via_registry_and_bad_files(smes_dir, tmp_path):
    from priors.actions import export_smes, import_smes

    rec, path, status, assumed = import_smes(smes_dir / FILES[0], name="diving-smes", version="1.0.0",
                                             registry=tmp_path)
    assert status == "published" and "scatter" in assumed
    assert import_smes(smes_dir / FILES[0], name="diving-smes", version="1.0.0", registry=tmp_path)[2] == "unchanged"
    out = export_smes("diving-smes@latest", tmp_path / "o.json", registry=tmp_path)
    assert out.read_bytes() == (smes_dir / FILES[0]).read_bytes()
    assert Registry(tmp_path).resolve("diving-smes@1.0.0").representation == "smpl_body"
    bad = tmp_path / "bad.json"
    bad.write_text('{"mean": [0, 0], "basis": [[1, 1], [0, 1]], "eigenv": [1, 1]}')
    with pytest.raises(ArtifactFormatError, match="not orthonormal"):
        read_smes(bad)


def test_export_of_a_built_prior_uses_scatter(built):
    import json

    sp = built.artifact.spaces["twist"]
    data = json.loads(smes_text(built.artifact, "twist"))
    np.testing.assert_allclose(data["eigenv"], sp.eigenvalues * (sp.n_frames - 1))
    assert np.array(data["basis"]).shape == (69, sp.num_components)
