"""Session-level operations behind the `sportscap capture` commands: each is one call, returns a summary dict."""
from __future__ import annotations

import csv
import logging
import time
from pathlib import Path

import numpy as np

from capture.calibration import BoardSpec, CameraModel, calibrate_intrinsics, iter_images, solve_extrinsics
from capture.camera import OpenCVSource, record
from capture.errors import CalibrationError, SyncBoxError
from capture.syncbox import SyncBox
from core.errors import MissingFileError

log = logging.getLogger(__name__)


def probe_box(port: str, *, seconds: float = 3.0, log_path: str | Path | None = None) -> dict:
    """HELLO + STATUS + pings for `seconds`; the clock offset/drift estimate from the pings."""
    import tempfile

    tmp = None
    if log_path is None:
        tmp = tempfile.TemporaryDirectory(prefix="sportscap-probe-")
        log_path = Path(tmp.name) / "probe.jsonl"
    try:
        with SyncBox(port, log_path=log_path) as box:
            st = box.status()
            pings = []
            end = time.monotonic() + max(0.2, seconds)
            while time.monotonic() < end:
                pings.append(box.ping())
                time.sleep(0.05)
            fit = box.clock_fit() if len(pings) >= 3 else None
            rtt = np.array([p.rtt_s for p in pings]) * 1e3
            return {"port": port, "box_id": box.info.box_id, "firmware": box.info.firmware,
                    "protocol": box.info.protocol, "state": st.get("state"), "pulses": int(st.get("n", "0")),
                    "rate_hz": float(st.get("rate", "nan")), "pings": len(pings),
                    "rtt_ms_median": round(float(np.median(rtt)), 3), "rtt_ms_max": round(float(rtt.max()), 3),
                    "drift_ppm": round(fit.drift_ppm, 2) if fit else None,
                    "offset_s": round(float(fit.host_to_device(time.monotonic()) - time.monotonic()), 6) if fit else None,
                    "modem_lines": {k: ("n/a" if v is None else v) for k, v in box.modem_status().items()},
                    "faults": [f["event"] for f in box.faults]}
    finally:
        if tmp is not None:
            tmp.cleanup()


def record_session(camera: str, session: str | Path, *, box_port: str | None = None, frames: int | None = None,
                   duration_s: float | None = None, codec: str = "MJPG", rate_hz: float | None = None,
                   pace: bool | None = None) -> dict:
    """Record `camera` (index or file) into `session`; with `box_port`, ARM/START the box around it."""
    session = Path(session)
    source = OpenCVSource(camera)
    pace = source.is_file if pace is None else pace
    box = None
    try:
        if box_port is not None:
            box = SyncBox(box_port, log_path=session / "sync.jsonl")
            box.open()
            box.arm(rate_hz=rate_hz)
            for _ in range(5):  # round trips anchor the clock offset (the pulses fix the drift)
                box.ping()
            box.start()
            box.wait_until(lambda b: b.latest_pulse is not None, 2.0)
        res = record(source, session, frames=frames, duration_s=duration_s, codec=codec, box=box, pace=pace)
        summary = {"session": str(session), "video": str(res.video), "stamps": str(res.stamps), "frames": res.n_frames,
                   "fps": res.fps, "size": list(res.size), "codec": res.codec, "dropped": res.dropped.to_dict()}
        if box is not None:
            for _ in range(5):
                box.ping()
            box.stop()
            fit = box.clock_fit()
            summary["box"] = {"port": box_port, "pulses": int(box.latest_pulse.n) if box.latest_pulse else 0,
                              "drift_ppm": fit.drift_ppm, "faults": sorted({f["event"] for f in box.faults}),
                              "log": str(box.log_path)}
        return summary
    finally:
        source.release()
        if box is not None:
            try:
                box.close()
            except SyncBoxError as exc:
                log.warning("closing the box: %s", exc)


def read_point_pairs(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """CSV with header u,v,x,y,z: (N, 2) pixels, (N, 3) metres world Y up."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError("point file not found", path=path)
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    try:
        arr = np.array([[float(r[k]) for k in ("u", "v", "x", "y", "z")] for r in rows], dtype=np.float64)
    except (KeyError, ValueError, TypeError) as exc:
        raise CalibrationError(f"needs a header u,v,x,y,z and numeric rows ({exc})", path=path) from None
    return arr[:, :2].reshape(-1, 2), arr[:, 2:].reshape(-1, 3)


def calibrate_camera(images: str | Path, board: str, out: str | Path, *, max_rms_px: float = 1.0, step: int = 1,
                     world_points: str | Path | None = None) -> dict:
    """ChArUco intrinsics from `images` (folder, image, video) -> `out` (camera.json); optionally the pose."""
    spec = BoardSpec.parse(board)
    res = calibrate_intrinsics(iter_images(images, step=max(1, step)), spec, max_rms_px=max_rms_px)
    cam = res.camera
    if world_points is not None:
        uv, X = read_point_pairs(world_points)
        cam = solve_extrinsics(cam, uv, X)
    cam.save(out)
    d = {"n_views": cam.n_views, "skipped": len(res.skipped), "rms_px": cam.rms_px, "K": cam.K.tolist(),
         "dist": cam.dist.tolist(), "image_size": list(cam.image_size),
         "worst_view": res.view_names[int(np.argmax(res.view_rms_px))], "worst_view_rms_px": float(res.view_rms_px.max())}
    if cam.has_pose:
        d["extrinsics"] = cam.extrinsics
    return d


def pose_camera(camera_file: str | Path, points: str | Path, out: str | Path) -> dict:
    """Solve the camera's mocap-world pose from a u,v,x,y,z CSV and write the camera file."""
    cam = CameraModel.load(camera_file)
    uv, X = read_point_pairs(points)
    posed = solve_extrinsics(cam, uv, X)
    posed.save(out)
    return posed.extrinsics


__all__ = ["calibrate_camera", "pose_camera", "probe_box", "read_point_pairs", "record_session"]
