"""`sportscap fit export`: AMASS files an AMASS user's own reader rebuilds to the fit's joints (Z-up, SMPL-H
poses, trans about the root joint), honest body-model keys, gender from the manifest, the format from the
suffix, and virtual-marker C3Ds under the trial's own labels."""
from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pytest
import torch

import cli
from body.amass import amass_arrays, body_model_family, body_model_gender
from body.loaders import DEFAULT_MODEL_PATH, load_body_arrays
from body.testing import make_toy_smpl_arrays, write_smplx_npz
from mocap_ingest.axes import y_up_to_lab
from mocap_ingest.c3d_write import write_c3d
from simulate.synthetic_trial import make_synthetic_trial

FAST = {"calib_frames": 10, "calib_iters": 3, "anneal": (1.0, 0.25)}
# AMASS's world from ours, written out: x stays, y (up) becomes z, z becomes -y.
Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def amass_user_joints(npz, arrays):
    """An AMASS user's reader: poses[:, :66] (+ zeros for SMPL's hands), trans, betas, mocap_framerate; SMPL
    forward kinematics in plain numpy/scipy with the same body model. Returns joints (T, 24, 3), frame rate."""
    from scipy.spatial.transform import Rotation

    with np.load(npz, allow_pickle=False) as d:
        poses, trans, betas, fps = d["poses"], d["trans"], d["betas"], float(d["mocap_framerate"])
    T = len(poses)
    pose = np.concatenate([poses[:, :66], np.zeros((T, 6))], axis=1).reshape(T, 24, 3)
    rest = arrays.J_regressor @ (arrays.v_template + arrays.shapedirs[:, :, :len(betas)] @ betas)
    R = Rotation.from_rotvec(pose.reshape(-1, 3)).as_matrix().reshape(T, 24, 3, 3)
    Rw, p = np.empty_like(R), np.empty((T, 24, 3))
    for j, a in enumerate(arrays.parents):
        if a < 0:
            Rw[:, j], p[:, j] = R[:, j], rest[j]
        else:
            Rw[:, j] = Rw[:, a] @ R[:, j]
            p[:, j] = p[:, a] + Rw[:, a] @ (rest[j] - rest[a])
    return p + trans[:, None], fps


def fit_joints_z_up(fit, arrays):
    from body.model import BodyModel

    v = fit.frame_valid
    with torch.no_grad():
        out = BodyModel(arrays, dtype=torch.float64)(torch.as_tensor(fit.poses[v]),
                                                      torch.as_tensor(fit.betas)[None].expand(int(v.sum()), -1),
                                                      torch.as_tensor(fit.trans[v]))
    return out.joints.numpy() @ Z_UP.T


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A session (manifest: female) of one synthetic trial whose first marker the file calls LFWT (CMU's name
    of LASI), fitted with the toy model (read from an .npz, as users pass --body-model)."""
    from body.markers import MarkerLayout
    from fit import FitConfig, fit_store
    from fit.fit_io import read_fit
    from mocap_ingest.store import Store

    tmp = tmp_path_factory.mktemp("amass")
    npz = write_smplx_npz(make_toy_smpl_arrays(num_betas=4), tmp / "toy.npz", with_names=False)
    model = load_body_arrays(npz)
    st = make_synthetic_trial(model, frames=80, noise_m=0.001, seed=5)
    file_labels = ["LFWT", *st.trial.labels[1:]]
    folder = tmp / "S01"
    folder.mkdir()
    write_c3d(folder / "walk.c3d", st.trial.markers, file_labels, st.trial.rate_hz, subject="A01")
    store = tmp / "store"
    assert cli.main(["session", "init", str(folder), "--sport", "diving", "--athlete", "A01", "--sex", "female",
                     "--marker-set", "plug-in-gait-39", "--id", "S01"]) == 0
    assert cli.main(["ingest", str(folder), "--store", str(store)]) == 0
    M = len(st.vertex_ids)
    layout = MarkerLayout("toy", ("LASI", *st.trial.labels[1:]), st.vertex_ids, np.full(M, 0.0095), ("",) * M,
                          model.model_id, model.digest)
    cfg = FitConfig(**FAST)
    with Store.open(store) as s:
        trial_id = s.trials()[0].trial_id
    (outcome,) = fit_store(store, trial_id, layout=layout, cfg=cfg, model=model)
    with Store.open(store) as s:
        fit = read_fit(s.fit_path(outcome.fit_id))
    return {"store": str(store), "fit_id": outcome.fit_id, "fit": fit, "model": model, "npz": str(npz), "tmp": tmp}


def export(session, out, *extra):
    return cli.main(["fit", "export", session["fit_id"], "--out", str(out), "--store", session["store"],
                     "--body-model", session["npz"], *extra])


def test_an_amass_users_reader_rebuilds_the_fits_joints_in_z_up(session, capsys):
    out = session["tmp"] / "walk.npz"
    assert export(session, out) == 0
    fit, model = session["fit"], session["model"]
    joints, fps = amass_user_joints(out, model)
    ref = fit_joints_z_up(fit, model)
    v = fit.frame_valid
    err = np.linalg.norm(joints[v] - ref, axis=-1).max()
    assert err < 1e-5, f"max joint error {err:.3e} m"
    assert fps == fit.rate_hz
    assert (joints[:, 15, 2] > joints[:, 0, 2] + 0.3).all()          # the head is above the pelvis along +Z
    with np.load(out, allow_pickle=False) as d:
        assert d["poses"].shape == (80, 156) and not d["poses"][:, 66:].any()
        assert float(d["mocap_frame_rate"]) == fit.rate_hz and str(d["gender"]) == "female"
        assert str(d["surface_model_type"]) == "smpl" and str(d["up_axis"]) == "Z"
        np.testing.assert_array_equal(d["world_rotation"], y_up_to_lab("+Z"))   # the C3D export's lab frame too
        np.testing.assert_allclose(d["smpl_hand_pose"], fit.poses[:, 22:24].reshape(-1, 6), atol=1e-12)
        assert str(d["body_model_digest"]) == model.digest


def test_pose_width_72_keeps_smpls_hands(session, capsys):
    out = session["tmp"] / "walk72.npz"
    assert export(session, out, "--pose-width", "72", "--format", "amass") == 0
    fit = session["fit"]
    with np.load(out) as d:
        poses = d["poses"].reshape(-1, 24, 3)
    np.testing.assert_allclose(poses[:, 1:], fit.poses[:, 1:], atol=1e-12)
    assert export(session, session["tmp"] / "bad.npz", "--pose-width", "100") == 2
    assert "pose width 100" in capsys.readouterr().err
    assert not (session["tmp"] / "bad.npz").exists()


def test_the_format_follows_the_suffix_and_a_mismatch_is_refused(session, capsys):
    from mocap_ingest.c3d_read import read_trial

    c3d = session["tmp"] / "virtual.c3d"
    assert export(session, c3d) == 0                                  # no --format: a real C3D
    back = read_trial(c3d)
    assert back.num_frames == 80 and back.raw_labels[0] == "A01:LFWT" and "A01:LASI" not in back.raw_labels
    capsys.readouterr()
    for name, fmt in (("x.c3d", "amass"), ("x.npz", "c3d"), ("x", "amass")):
        assert export(session, session["tmp"] / name, "--format", fmt) == 2
        err = capsys.readouterr().err
        assert err.startswith("sportscap: error:") and f"--format {fmt}" in err and len(err.splitlines()) == 1
        assert not (session["tmp"] / name).exists()
    assert export(session, session["tmp"] / "x.bvh") == 2
    assert "cannot tell the export format" in capsys.readouterr().err


def test_another_body_model_is_refused(session, capsys):
    assert cli.main(["fit", "export", session["fit_id"], "--out", str(session["tmp"] / "d.npz"),
                     "--store", session["store"]]) == 2                # the default model, not the fit's toy
    assert "pass the same --body-model" in capsys.readouterr().err


def test_rotation_about_the_root_joint_not_the_origin():
    """trans' = R (trans + J0) - J0: the rotated body is the old one rotated about the world origin."""
    from body.model import BodyModel

    toy = make_toy_smpl_arrays(num_betas=4)
    rng = np.random.default_rng(0)
    poses, trans, betas = rng.normal(0, 0.4, (5, 24, 3)), rng.normal(0, 1, (5, 3)), rng.normal(0, 1, 4)
    a = amass_arrays(poses, trans, betas, toy, rate_hz=100.0, pose_width=72)
    bm = BodyModel(toy, dtype=torch.float64)
    b = torch.as_tensor(betas)[None].expand(5, -1)
    with torch.no_grad():
        old = bm(torch.as_tensor(poses), b, torch.as_tensor(trans))
        new = bm(torch.as_tensor(a["poses"].reshape(5, 24, 3)), b, torch.as_tensor(a["trans"]))
    np.testing.assert_allclose(new.vertices.numpy(), old.vertices.numpy() @ Z_UP.T, atol=1e-12)
    assert not np.allclose(a["trans"], trans @ Z_UP.T, atol=1e-3)     # R @ trans alone would be wrong


def test_surface_model_type_says_which_model_the_betas_belong_to(tmp_path, caplog):
    toy = make_toy_smpl_arrays(num_betas=4)
    poses, trans, betas = np.zeros((2, 24, 3)), np.zeros((2, 3)), np.zeros(4)

    default = load_body_arrays("default")
    by_path = load_body_arrays(DEFAULT_MODEL_PATH)
    assert body_model_family(default) is None and body_model_family(by_path) is None
    d = amass_arrays(poses, trans, np.zeros(default.num_betas), default, rate_hz=60.0, gender="male")
    assert str(d["surface_model_type"]) == default.model_id and str(d["gender"]) == "male"
    assert "not SMPL betas" in str(d["betas_note"]) and default.digest in str(d["betas_note"])
    assert str(d["body_model_digest"]) == default.digest

    female = load_body_arrays(write_smplx_npz(toy, tmp_path / "SMPL_FEMALE.npz", with_names=False))
    assert body_model_family(female) == "smpl" and body_model_gender(female) == "female"
    with caplog.at_level(logging.WARNING, logger="body.amass"):
        f = amass_arrays(poses, trans, betas, female, rate_hz=60.0, gender="male")
    assert str(f["gender"]) == "female" and str(f["subject_gender"]) == "male" and "SMPL betas" in str(f["betas_note"])
    assert any("female model" in r.getMessage() for r in caplog.records)

    smplh = dataclasses.replace(toy, meta={"format": "smplx-npz", "layout": "smplh",
                                           "source": "/models/smplh/male/model.npz"})
    h = amass_arrays(poses, trans, betas, smplh, rate_hz=60.0)
    assert str(h["surface_model_type"]) == "smplh" and str(h["gender"]) == "male"
    assert body_model_family(toy) is None            # an in-memory model: its betas are not SMPL's either
    assert str(amass_arrays(poses, trans, betas, toy, rate_hz=60.0)["surface_model_type"]) == toy.model_id

