"""The simulated capture day end to end: calibrate (ChArUco), pose the camera (board with a known mocap pose),
record with the simulated box (100 ppm drift, dropped frames), render the video with pyvista from a known
motion, align, export pairs (pairs.export, pairs.actions); 2D joints checked against the TRUE camera within 2 px."""
from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest
import torch

import body
from body.testing import make_toy_smpl_arrays
from capture.align import align_session
from body.keypoints import body25_map
from capture.boxsim import PtyBox
from capture.calibration import BoardSpec, CameraModel, calibrate_intrinsics, extrinsics_from_board
from capture.camera import record
from pairs.export import FitArrays, export_session, interpolate_fit
from capture.synthetic import render_board_view
from capture.syncbox import SyncBox
from capture.testing import PacedBlankCamera

W, H = 640, 480
K_TRUE = np.array([[600.0, 0, W / 2 - 0.5], [0, 600.0, H / 2 - 0.5], [0, 0, 1]])


def look_at(C, target):
    z = np.asarray(target, float) - C
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, -1.0, 0.0])
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    return R, -R @ C


def make_motion(T=480, rate=120.0):
    t = np.arange(T) / rate
    poses = np.zeros((T, 24, 3))
    poses[:, 0, 1] = 0.6 * np.sin(0.8 * t)            # turning about the vertical axis
    poses[:, 16, 2] = -1.2 + 0.5 * np.sin(3 * t)      # left shoulder: arm down and swinging
    poses[:, 17, 2] = 1.2 - 0.5 * np.sin(3 * t)
    poses[:, 18, 1] = -0.8 * (1 + np.sin(2 * t))       # elbows
    poses[:, 1, 0] = -0.5 * np.sin(2.5 * t)           # hips and knees
    poses[:, 2, 0] = 0.5 * np.sin(2.5 * t)
    poses[:, 4, 0] = 0.6 * (1 + np.sin(2.5 * t))
    trans = np.stack([0.4 * np.sin(0.7 * t), np.zeros(T), 0.3 * np.cos(0.5 * t)], 1)
    return FitArrays(np.array([0.3, -0.2, 0.0, 0.1]), poses, trans, rate, np.ones(T, bool), source="synthetic")


@pytest.fixture(scope="module")
def day(tmp_path_factory, pinhole_board_views):
    root = tmp_path_factory.mktemp("day")
    model = body.BodyModel(make_toy_smpl_arrays())
    R_true, t_true = look_at(np.array([1.2, 1.4, 3.6]), [0.0, 0.9, 0.0])
    true_cam = CameraModel(K_TRUE, np.zeros(5), (W, H), R=R_true, t=t_true)
    # 1. Intrinsics from hand-held ChArUco views (rendered through the same camera).
    spec, K, views = pinhole_board_views
    assert np.array_equal(K, K_TRUE)
    rng = np.random.default_rng(12)
    cam = calibrate_intrinsics([(str(i), v) for i, v in enumerate(views)], spec).camera
    # 2. Extrinsics: a large board put at three places in the volume, its pose known from mocap markers on
    #    it each time (one far-away plane alone leaves the camera's distance poorly fixed).
    big = BoardSpec.parse("5x4:0.3:0.22:DICT_4X4_50")
    bviews, placements = [], []
    for yaw, pos in ((0.3, [-0.75, 1.6, -0.4]), (-0.4, [-1.2, 1.7, 1.0]), (0.9, [0.3, 1.5, -1.4])):
        T_bw = np.eye(4)
        T_bw[:3, :3] = cv2.Rodrigues(np.array([0.0, yaw, 0.0]))[0] @ np.diag([1.0, -1.0, -1.0])
        T_bw[:3, 3] = pos                                  # top-left corner; the board hangs down and faces +z
        R_bc, t_bc = R_true @ T_bw[:3, :3], R_true @ T_bw[:3, 3] + t_true
        bviews.append(render_board_view(big, K_TRUE, np.zeros(5), (W, H), cv2.Rodrigues(R_bc)[0].ravel(), t_bc,
                                        rng=rng).image)
        placements.append(T_bw)
    posed = extrinsics_from_board(cam, bviews, placements, spec=big)
    # 3. Record: simulated box + a 30 fps camera that drops two frames.
    fit = make_motion()
    session = root / "session"
    with PtyBox(rate_hz=120, drift_ppm=100.0, offset_s=77.0) as sim:
        with SyncBox(sim.port, log_path=session / "sync.jsonl") as box:
            box.arm(rate_hz=120)
            box.start()
            assert box.wait_until(lambda b: b.latest_pulse is not None and b.latest_pulse.n > 12, 60)
            rec = record(PacedBlankCamera(40, (W, H), drop={15, 16}), session, box=box)
            for _ in range(5):
                box.ping()
            box.stop()
        start = sim.start_device_s
        truth_frames = lambda host: (np.array([sim.device_time(h) for h in host]) - start) * 120.0
    # 4. What the camera saw: the body at each frame's true mocap time, rendered by the TRUE camera.
    al = align_session(session)
    truth = truth_frames(al.host_s)
    # A gap in the fit around the middle recorded frame, put where the host's pacing actually put that frame
    # (a stall early in the recording can make the frames after it arrive in a burst past a fixed gap).
    mid = int(round(truth[len(truth) // 2]))
    valid = np.ones(len(fit.poses), bool)
    valid[mid - 3:mid + 4] = False
    fit = dataclasses.replace(fit, valid=valid)
    poses, trans, ok = interpolate_fit(fit, truth)
    with torch.no_grad():
        out = model(torch.as_tensor(poses, dtype=torch.float32),
                    torch.as_tensor(np.tile(fit.betas, (len(poses), 1)), dtype=torch.float32),
                    torch.as_tensor(trans, dtype=torch.float32))
    verts, joints = out.vertices.double().numpy(), out.joints.double().numpy()
    from capture.synthetic_video import render_body_frames, write_video

    write_video(session / "video.avi", render_body_frames(true_cam, model.arrays.faces, verts), 30.0)
    labels = (np.arange(len(fit.poses)) >= 100).astype(np.int64)
    res = export_session(session, posed, fit, model, root / "dataset", submotion=labels, submotions=("run", "jump"))
    return dict(root=root, model=model, true_cam=true_cam, cam=posed, fit=fit, session=session, rec=rec, al=al,
                truth=truth, ok=ok, verts=verts, joints=joints, res=res)


def test_calibration_and_pose_of_the_day(day):
    cam, true_cam = day["cam"], day["true_cam"]
    print(f"calibration RMS {cam.rms_px:.3f} px, pose residual {cam.extrinsics['residual_mm']:.2f} mm "
          f"/ {cam.extrinsics['rms_px']:.3f} px")
    assert cam.rms_px < 0.5
    assert cam.extrinsics["rms_px"] < 0.5 and cam.extrinsics["residual_mm"] < 2.0
    C_est, C_true = -cam.R.T @ cam.t, -true_cam.R.T @ true_cam.t
    assert np.linalg.norm(C_est - C_true) < 0.02


def test_alignment_and_faults_of_the_day(day):
    al, truth, rec = day["al"], day["truth"], day["rec"]
    err = np.abs(al.mocap_frame - truth)
    print(f"alignment error max {err.max():.4f} mocap frames; drift {al.clock.drift_ppm:.1f} ppm")
    assert err.max() < 1.0
    # Both lost frames are found; a host stall spanning the drop can put the gap earlier, never later (the
    # exact placement is tested on a fake clock in test_camera.py).
    assert sum(n for k, n in rec.dropped.gaps if k <= 15) == 2, rec.dropped.gaps


def test_pairs_match_the_true_camera(day):
    import h5py

    res, true_cam, model = day["res"], day["true_cam"], day["model"]
    with h5py.File(res.path, "r") as f:
        j2d_frame = f["joints2d_frame"][()]
        vframe = f["video_frame"][()]
        vis = f["visibility"][()]
        j2d, bbox, sub = f["joints2d"][()], f["bbox"][()], f["submotion"][()]
        images = f["images"][()]
    al = day["al"]
    row = {int(v): i for i, v in enumerate(al.video_frame)}
    rows = np.array([row[int(v)] for v in vframe])
    a = model.arrays
    bmap = body25_map(a.v_template, a.weights)
    kp_true = bmap.keypoints(day["joints"][rows], day["verts"][rows])
    uv_true = true_cam.project(kp_true) + 0.5
    err = np.linalg.norm(j2d_frame - uv_true, axis=-1)
    print(f"2D keypoints vs the true camera: max {err.max():.3f} px, median {np.median(err):.3f} px over {len(vframe)} pairs")
    assert err.max() < 2.0
    # Frames on the fit gap are left out, the rest are in. A frame within the alignment error (< 1 mocap
    # frame, test above; larger on a busy host) of the gap's edge may fall on either side of it.
    fit, truth, ok = day["fit"], day["truth"], day["ok"]
    early, late = interpolate_fit(fit, truth - 1.0)[2], interpolate_fit(fit, truth + 1.0)[2]
    assert int((ok & early & late).sum()) <= res.n_pairs <= int((ok | early | late).sum())
    assert res.n_without_fit >= 1 and res.n_pairs < int(ok.size)
    # Crops: keypoints inside, the body visible in the crop (not background).
    size = images.shape[1]
    assert (j2d >= 0).all() and (j2d <= size).all()
    assert images.reshape(len(images), -1).std(axis=1).min() > 5
    # Crop coordinates are the frame coordinates through the box.
    assert np.allclose((j2d_frame - bbox[:, None, :2]) * size / bbox[:, None, 2:3], j2d, atol=1e-3)
    assert set(np.unique(sub)) <= {0, 1}
    assert 0.3 < (vis == 2).mean() < 1.0 and (vis == 1).any()


def test_rendered_video_matches_the_camera_model(day):
    """The renderer's camera is the OpenCV model: flat silhouette centroid vs the rasterized projection."""
    from capture.synthetic_video import render_body_frames

    verts = day["verts"][:1]
    img = next(render_body_frames(day["true_cam"], day["model"].arrays.faces, verts, color="white",
                                  background="black", lighting=False))
    mask = img[..., 0] > 127
    ref = np.zeros(mask.shape, np.uint8)
    uv = day["true_cam"].project(verts[0])
    for p in np.round(uv[np.asarray(day["model"].arrays.faces)] * 16).astype(np.int32):
        cv2.fillConvexPoly(ref, p, 1, shift=4)
    d = np.array(np.nonzero(mask)).mean(1) - np.array(np.nonzero(ref)).mean(1)
    print(f"silhouette centroid vs projection: {np.round(d, 3)} px (row, col)")
    assert np.linalg.norm(d) < 0.5


def test_trainer_reads_the_export(day):
    """The export goes through the format's writer: `read_pairs` gives back what is in the file, and the
    export's own datasets and attribute are there beside the format's."""
    import h5py

    from body.keypoints import BODY25_NAMES
    from pairs.format import read_pairs

    data = read_pairs(day["res"].path.parent)
    assert len(data) == day["res"].n_pairs and data.submotions == ("run", "jump")
    assert data.poses.shape == (len(data), 72) and data.joints3d.shape == (len(data), 24, 3)
    core = ("images", "joints2d", "visibility", "bbox", "submotion", "poses", "betas", "joints3d", "split")
    with h5py.File(day["res"].path, "r") as f:
        for name in core:
            assert np.array_equal(getattr(data, name), f[name][()]), name
        assert set(f) - set(core) == {"video_frame", "mocap_frame", "joints2d_frame", "keypoints3d_world",
                                      "joints3d_world", "poses_world", "trans_world"}
        assert all(len(f[k]) == len(data) for k in f)
        assert json.loads(f.attrs["body25_names"]) == list(BODY25_NAMES)
    assert data.source == "capture" and data.meta["exporter"] == "pairs.export"


def test_export_pairs_command_reads_the_fit_from_the_store(day, tmp_path, capsys):
    """`sportscap capture export-pairs`: fit from the lab store, camera from the session, labels from a CSV."""
    import h5py

    import cli
    from body.testing import write_smplx_npz
    from mocap_ingest.c3d_write import write_c3d
    from fit import Fit, write_fit
    from mocap_ingest.store import Store

    fit, model = day["fit"], day["model"]
    session = day["session"]
    day["cam"].save(session / "camera.json")
    body_file = write_smplx_npz(model.arrays, tmp_path / "toy.npz")
    T, labels = len(fit.poses), ["LASI", "RASI", "LKNE", "RKNE"]
    (tmp_path / "lab").mkdir()
    c3d = write_c3d(tmp_path / "lab" / "trial.c3d", np.random.default_rng(0).normal(0, 0.3, (T, 4, 3)) + [0, 1, 0],
                    labels, 120.0)
    (tmp_path / "labels.csv").write_text("start,end,label\n0,99,run\n100,479,jump\n")  # frames, end inclusive
    with Store.open(tmp_path / "store") as st:
        rec = st.ingest_file(c3d, annotation=tmp_path / "labels.csv").trials[0]
        f = Fit(trial_id=rec.trial_id, subject=None, rate_hz=120.0, betas=fit.betas, poses=fit.poses, trans=fit.trans,
                frame_valid=fit.valid, marker_labels=tuple(labels), marker_residual_mm=np.full((T, 4), 3.0),
                outlier=np.zeros((T, 4), bool), marker_anchors=np.arange(4), marker_points=np.zeros((4, 3)),
                marker_drift_mm=np.zeros(4), layout_vertex_ids=np.arange(4), layout_name="test",
                body_model_id="toy", body_model_digest="d" * 64)
        st.add_fit(rec.trial_id, write_fit(tmp_path / "f.h5", f), {"k": 1}, {}, "d" * 64)
    out = tmp_path / "ds"
    args = ["capture", "export-pairs", str(session), "--store", str(tmp_path / "store"), "--trial", rec.trial_id,
            "--out", str(out), "--body-model", str(body_file), "--labels", str(tmp_path / "labels.csv")]
    assert cli.main(args) == 0, capsys.readouterr().err
    assert "pairs to" in capsys.readouterr().out
    with h5py.File(out / "pairs.h5", "r") as a, h5py.File(day["res"].path, "r") as b:
        assert np.allclose(a["joints2d_frame"][()], b["joints2d_frame"][()], atol=1e-3)
        assert np.array_equal(a["submotion"][()], b["submotion"][()])
        assert json.loads(a.attrs["submotions"]) == ["run", "jump"]
    assert cli.main(args) == 1 and "already exists" in capsys.readouterr().err
    no_fit = [a for a in args if a not in ("--trial", rec.trial_id)]
    assert cli.main(no_fit[:-6] + ["--out", str(tmp_path / "x")] + no_fit[-4:]) == 2  # neither --fit nor --trial
    assert "exactly one of --fit" in capsys.readouterr().err
    # without --labels: the trial's annotation as parsed at ingest (the stored file is not parsed again)
    from pathlib import Path

    Path(rec.annotation_path).chmod(0o644)
    Path(rec.annotation_path).write_text("not an annotation")
    assert cli.main(args[:-2] + ["--out", str(tmp_path / "ds2")]) == 0, capsys.readouterr().err
    with h5py.File(out / "pairs.h5", "r") as a, h5py.File(tmp_path / "ds2" / "pairs.h5", "r") as b:
        assert np.array_equal(a["submotion"][()], b["submotion"][()]) and a.attrs["submotions"] == b.attrs["submotions"]
    # the library call behind the command: a fit id instead of a trial, a frozen result
    from pairs.actions import export_from_store

    with Store.open(tmp_path / "store", create=False) as st:
        fit_id = st.latest_fits()[rec.trial_id].fit_id
    res = export_from_store(session, tmp_path / "ds3", fit_id=fit_id, store=tmp_path / "store", body_model=body_file,
                            every=2)
    assert res.path == tmp_path / "ds3" / "pairs.h5" and 0 < res.n_pairs < day["res"].n_pairs
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.n_pairs = 0
