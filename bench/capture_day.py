"""The simulated capture day with the built-in default body model: calibrate, pose, record, render, export.

    python bench/capture_day.py [--frames 60] [--views 14] [--body-model default]

Prints the calibration RMS, the camera-pose residual, the alignment error against the simulated box's
true clock, the 2D keypoint error of the exported pairs against the TRUE camera, the visible fraction and
the time per step. Camera: 640x480, f = 600 px, 4 m from the subject; box: 120 Hz, 100 ppm drift.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    import cv2
    import torch

    from body import load_body_model
    from capture.align import align_session
    from body.keypoints import body25_map
    from capture.boxsim import PtyBox
    from capture.calibration import BoardSpec, CameraModel, calibrate_intrinsics, extrinsics_from_board
    from capture.camera import record
    from capture.testing import PacedBlankCamera
    from pairs.export import FitArrays, export_session, interpolate_fit
    from capture.synthetic import camera_rays, random_board_poses, render_board_view
    from capture.synthetic_video import render_body_frames, write_video
    from capture.syncbox import SyncBox

    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--views", type=int, default=14)
    ap.add_argument("--body-model", default="default")
    a = ap.parse_args()
    torch.set_num_threads(1)
    W, H = 640, 480
    K = np.array([[600.0, 0, W / 2 - 0.5], [0, 600.0, H / 2 - 0.5], [0, 0, 1]])
    C = np.array([1.2, 0.6, 4.0])
    z = np.array([0.0, 0.0, 0.0]) - C
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, -1.0, 0.0])
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    true_cam = CameraModel(K, np.zeros(5), (W, H), R=R, t=-R @ C)
    model = load_body_model(a.body_model)
    tick = time.perf_counter()
    spec = BoardSpec.parse("7x5:0.04:0.03:DICT_5X5_100")
    rng = np.random.default_rng(3)
    rays = camera_rays(K, np.zeros(5), (W, H), 2)
    views = [(str(i), render_board_view(spec, K, np.zeros(5), (W, H), r, t, rng=rng, rays=rays).image)
             for i, (r, t) in enumerate(random_board_poses(spec, K, (W, H), a.views, rng))]
    cam = calibrate_intrinsics(views, spec).camera
    big = BoardSpec.parse("5x4:0.3:0.22:DICT_4X4_50")
    bviews, placements = [], []
    for yaw, pos in ((0.3, [-0.75, 0.7, -0.5]), (-0.4, [-1.2, 1.0, 1.2]), (0.9, [0.3, 0.9, -1.5])):
        T_bw = np.eye(4)
        T_bw[:3, :3] = cv2.Rodrigues(np.array([0.0, yaw, 0.0]))[0] @ np.diag([1.0, -1.0, -1.0])
        T_bw[:3, 3] = pos
        R_bc, t_bc = R @ T_bw[:3, :3], R @ T_bw[:3, 3] - R @ C
        bviews.append(render_board_view(big, K, np.zeros(5), (W, H), cv2.Rodrigues(R_bc)[0].ravel(), t_bc, rng=rng).image)
        placements.append(T_bw)
    posed = extrinsics_from_board(cam, bviews, placements, spec=big)
    t_cal = time.perf_counter() - tick
    T = 600
    tt = np.arange(T) / 120.0
    poses = np.zeros((T, 24, 3))
    poses[:, 0, 1] = 0.8 * np.sin(0.8 * tt)
    poses[:, 16, 2] = -1.1 + 0.5 * np.sin(3 * tt)
    poses[:, 17, 2] = 1.1 - 0.5 * np.sin(3 * tt)
    poses[:, 1, 0] = -0.5 * np.sin(2.5 * tt)
    poses[:, 2, 0] = 0.5 * np.sin(2.5 * tt)
    poses[:, 4, 0] = 0.6 * (1 + np.sin(2.5 * tt))
    trans = np.stack([0.4 * np.sin(0.7 * tt), np.zeros(T), 0.3 * np.cos(0.5 * tt)], 1)
    fit = FitArrays(np.zeros(10), poses, trans, 120.0)
    with tempfile.TemporaryDirectory() as d:
        session = Path(d) / "session"
        with PtyBox(rate_hz=120, drift_ppm=100.0) as sim:
            with SyncBox(sim.port, log_path=session / "sync.jsonl") as box:
                box.arm(rate_hz=120)
                box.start()
                box.wait_until(lambda b: b.latest_pulse is not None and b.latest_pulse.n > 5, 3)
                rec = record(PacedBlankCamera(a.frames, (W, H), drop={20, 21}), session, box=box)
                for _ in range(5):
                    box.ping()
                box.stop()
            start = sim.start_device_s
            al = align_session(session)
            truth = (np.array([sim.device_time(h) for h in al.host_s]) - start) * 120.0
        p, tr, ok = interpolate_fit(fit, truth)
        with torch.no_grad():
            out = model(torch.as_tensor(p, dtype=model.dtype), None, torch.as_tensor(tr, dtype=model.dtype))
        verts, joints = out.vertices.double().numpy(), out.joints.double().numpy()
        tick = time.perf_counter()
        n = write_video(session / "video.avi", render_body_frames(true_cam, model.arrays.faces, verts), 30.0)
        t_render = time.perf_counter() - tick
        tick = time.perf_counter()
        res = export_session(session, posed, fit, model, Path(d) / "dataset")
        t_export = time.perf_counter() - tick
        import h5py

        with h5py.File(res.path) as f:
            j2d, vf = f["joints2d_frame"][()], f["video_frame"][()]
    rows = np.searchsorted(al.video_frame, vf)
    bmap = body25_map(model.arrays.v_template, model.arrays.weights)
    err = np.linalg.norm(j2d - (true_cam.project(bmap.keypoints(joints[rows], verts[rows])) + 0.5), axis=-1)
    print(f"body model {model.model_id}: {model.num_vertices} vertices, {len(model.arrays.faces)} faces")
    print(f"calibration: {cam.n_views} views, RMS {cam.rms_px:.3f} px; fx {cam.K[0, 0]:.2f} (true 600), "
          f"cx {cam.K[0, 2]:.2f} (true {K[0, 2]}); pose from the board: {posed.extrinsics['rms_px']:.3f} px, "
          f"{posed.extrinsics['residual_mm']:.2f} mm RMS; camera centre error "
          f"{1000 * np.linalg.norm(-posed.R.T @ posed.t - C):.1f} mm  [{t_cal:.1f} s]")
    print(f"recording: {rec.n_frames} frames, dropped {rec.dropped.n_dropped} (2 injected) in gaps {rec.dropped.gaps}")
    print(f"alignment vs the true box clock: max {np.abs(al.mocap_frame - truth).max():.4f} mocap frames; "
          f"drift estimate {al.clock.drift_ppm:.1f} ppm (true 100, {al.clock.span_s:.1f} s span)")
    print(f"render: {n} frames in {t_render:.1f} s; export: {res.n_pairs} pairs in {t_export:.1f} s "
          f"({t_export / max(res.n_pairs, 1) * 1000:.0f} ms/pair)")
    print(f"2D keypoints vs the true camera: median {np.median(err):.3f} px, max {err.max():.3f} px; "
          f"visible {100 * res.visible_fraction:.0f}% of keypoints")


if __name__ == "__main__":
    main()
