"""ChArUco intrinsics on synthetic views of a KNOWN camera; extrinsics by PnP; the camera file."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from capture.calibration import BoardSpec, CameraModel, calibrate_intrinsics, extrinsics_from_board, solve_extrinsics
from capture.errors import BoardSpecError, CalibrationError, CameraFileError
from capture.synthetic import camera_rays, random_board_poses, render_board_view

SPEC = BoardSpec.parse("7x5:0.04:0.03:DICT_5X5_100")
K_TRUE = np.array([[600.0, 0, 322.0], [0, 605.0, 238.0], [0, 0, 1]])
DIST_TRUE = np.array([-0.12, 0.05, 0.0005, -0.0003, 0.0])
SIZE = (640, 480)


@pytest.fixture(scope="module")
def views():
    rng = np.random.default_rng(1)
    rays = camera_rays(K_TRUE, DIST_TRUE, SIZE, 2)
    return [render_board_view(SPEC, K_TRUE, DIST_TRUE, SIZE, r, t, rng=rng, rays=rays)
            for r, t in random_board_poses(SPEC, K_TRUE, SIZE, 18, rng)]


@pytest.fixture(scope="module")
def calibration(views):
    return calibrate_intrinsics([(f"v{i}", v.image) for i, v in enumerate(views)], SPEC)


def test_calibration_recovers_the_known_camera(calibration):
    cam = calibration.camera
    print(f"RMS {cam.rms_px:.3f} px; K {np.round(cam.K[[0, 1, 0, 1], [0, 1, 2, 2]], 2)}")
    assert cam.rms_px < 0.5
    assert np.allclose(np.diag(cam.K)[:2], np.diag(K_TRUE)[:2], rtol=0.01)
    assert np.allclose(cam.K[:2, 2], K_TRUE[:2, 2], atol=5.0)
    # The model as a whole, on held-out poses: the estimated camera, posed by PnP, explains the TRUE
    # corner pixels of new board views (a K/pose trade-off does not count against it; bad distortion does).
    rng = np.random.default_rng(99)
    X = SPEC.corner_points()
    worst = 0.0
    for rvec, tvec in random_board_poses(SPEC, K_TRUE, SIZE, 8, rng):
        uv = cv2.projectPoints(X, rvec, tvec, K_TRUE, DIST_TRUE)[0].reshape(-1, 2)
        posed = solve_extrinsics(cam, uv, X)
        worst = max(worst, posed.extrinsics["rms_px"])
    print(f"held-out views: worst view RMS {worst:.3f} px")
    assert worst < 0.5


def test_detected_corners_match_the_truth(views):
    from capture.calibration import detect_charuco

    c, ids = detect_charuco(views[0].image, SPEC)
    assert ids.size >= 20
    assert np.abs(c - views[0].corners[ids]).max() < 0.5


def test_refuses_a_calibration_over_the_limit(views):
    with pytest.raises(CalibrationError, match="over the 0.01 px limit"):
        calibrate_intrinsics([(f"v{i}", v.image) for i, v in enumerate(views)], SPEC, max_rms_px=0.01)
    with pytest.raises(CalibrationError, match="need at least 4"):
        calibrate_intrinsics([("blank", np.full((480, 640), 128, np.uint8))], SPEC)


def test_camera_file_round_trip_and_errors(calibration, tmp_path):
    p = calibration.camera.save(tmp_path / "camera.json")
    back = CameraModel.load(p)
    assert np.array_equal(back.K, calibration.camera.K) and back.board == SPEC and back.image_size == SIZE
    d = json.loads(p.read_text())
    d["version"] = 99
    (tmp_path / "new.json").write_text(json.dumps(d))
    with pytest.raises(CameraFileError, match="newer"):
        CameraModel.load(tmp_path / "new.json")
    (tmp_path / "junk.json").write_text("{")
    with pytest.raises(CameraFileError, match="not JSON"):
        CameraModel.load(tmp_path / "junk.json")


def test_extrinsics_by_pnp_recovers_the_pose():
    rng = np.random.default_rng(5)
    cam = CameraModel(K_TRUE, DIST_TRUE, SIZE)
    R = cv2.Rodrigues(np.array([0.3, -0.5, 0.1]))[0]
    t = np.array([0.2, -0.1, 4.0])
    X = rng.uniform([-1, 0, -1], [1, 2, 1], (30, 3))             # wand/board markers, world metres Y up
    uv = cv2.projectPoints(X, cv2.Rodrigues(R)[0], t, K_TRUE, DIST_TRUE)[0].reshape(-1, 2)
    posed = solve_extrinsics(cam, uv + rng.normal(0, 0.3, uv.shape), X)
    assert np.allclose(posed.R, R, atol=5e-3) and np.allclose(posed.t, t, atol=0.02)
    assert posed.extrinsics["rms_px"] < 0.6 and posed.extrinsics["residual_mm"] < 3.0
    assert np.abs(posed.project(X) - uv).max() < 1.0
    back = CameraModel.from_dict(json.loads(json.dumps(posed.to_dict())))
    assert np.allclose(back.R, posed.R) and back.extrinsics["n_points"] == 30


def test_extrinsics_from_a_board_view_with_known_world_pose(views, calibration):
    v = views[3]
    R_bc = cv2.Rodrigues(v.rvec)[0]
    # Choose a world: board -> world known (as markers on the board would give); camera pose follows.
    T_bw = np.eye(4)
    T_bw[:3, :3] = cv2.Rodrigues(np.array([np.pi / 2, 0, 0]))[0]
    T_bw[:3, 3] = [1.0, 1.2, -0.5]
    posed = extrinsics_from_board(calibration.camera, v.image, T_bw)
    # Truth: x_cam = R_bc x_board + t_bc, x_board = R_bw^T (x_world - t_bw).
    R_true = R_bc @ T_bw[:3, :3].T
    t_true = v.tvec - R_true @ T_bw[:3, 3]
    assert np.allclose(posed.R, R_true, atol=0.01) and np.allclose(posed.t, t_true, atol=0.01)
    assert posed.extrinsics["residual_mm"] < 1.0


@pytest.mark.parametrize("text", ["7x5", "2x5:0.04:0.03:DICT_5X5_100", "7x5:0.03:0.04:DICT_5X5_100",
                                  "7x5:0.04:0.03:DICT_NOPE"])
def test_bad_board_spec(text):
    with pytest.raises(BoardSpecError):
        BoardSpec.parse(text)
