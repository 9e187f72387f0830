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
from core.errors import MissingFileError, UserInputError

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
                   pace: bool | None = None, vicon: str | None = None, vicon_name: str | None = None,
                   vicon_path: str = "", follow_vicon: int | None = None, follow_timeout_s: float = 60.0) -> dict:
    """Record `camera` (index or file) into `session`; with `box_port`, ARM/START the box around it.

    vicon: 'HOST:PORT' of Nexus's remote trigger: CaptureStart (trial `vicon_name`, default the session
    folder's name, into Nexus folder `vicon_path`) right before the first frame, CaptureStop after the last
    (RESULT=CANCEL if the recording fails). follow_vicon: a UDP port instead: wait up to `follow_timeout_s`
    for Nexus to announce a capture start, record until it announces the stop (or frames/seconds/end of
    input). Either way every packet is logged to `session/vicon.jsonl`. A recording that fails or is
    interrupted leaves the box IDLE (`SyncBox.close` STOPs and DISARMs it).
    """
    from capture.vicon_udp import ViconListener, ViconTrigger

    if vicon is not None and follow_vicon is not None:
        raise UserInputError("give --vicon (trigger Nexus) or --follow-vicon (follow Nexus), not both")
    session = Path(session)
    source = OpenCVSource(camera)
    pace = source.is_file if pace is None else pace
    box = trigger = listener = None
    try:
        if vicon is not None:
            trigger = ViconTrigger(vicon, log_path=session / "vicon.jsonl")
        if follow_vicon is not None:
            listener = ViconListener(follow_vicon, log_path=session / "vicon.jsonl")
        if box_port is not None:
            box = SyncBox(box_port, log_path=session / "sync.jsonl")
            box.open()
            box.arm(rate_hz=rate_hz)
            for _ in range(5):  # round trips anchor the clock offset (the pulses fix the drift)
                box.ping()
            box.start()
            box.wait_until(lambda b: b.latest_pulse is not None, 2.0)

        def run(stop_when=None):
            return record(source, session, frames=frames, duration_s=duration_s, codec=codec, box=box, pace=pace,
                          stop_when=stop_when)

        vicon_summary = None
        if trigger is not None:
            name = vicon_name or session.name
            res = _record_triggered(trigger, name, vicon_path, run)
            (t0, start), (t1, stop) = trigger.sent[-2:]
            vicon_summary = {"mode": "trigger", "to": vicon, "name": name, "start_packet_id": start.packet_id,
                             "stop_packet_id": stop.packet_id, "start_host_s": t0, "stop_host_s": t1,
                             "log": str(trigger.log.path)}
        elif listener is not None:
            res, vicon_summary = _record_following(listener, follow_timeout_s, run)
        else:
            res = run()
        summary = {"session": str(session), "video": str(res.video), "stamps": str(res.stamps), "frames": res.n_frames,
                   "fps": res.fps, "size": list(res.size), "codec": res.codec, "dropped": res.dropped.to_dict(),
                   "interrupted": res.interrupted}
        if vicon_summary is not None:
            summary["vicon"] = vicon_summary
        if box is not None:
            for _ in range(5):  # post-roll clock anchors: nice to have, and the take is already on disk
                try:
                    box.ping()
                except SyncBoxError as exc:
                    log.warning("post-roll PING failed, the clock fit goes without it: %s", exc)
                    break
            box.stop()
            fit = box.clock_fit()
            summary["box"] = {"port": box_port, "pulses": int(box.latest_pulse.n) if box.latest_pulse else 0,
                              "drift_ppm": fit.drift_ppm, "faults": sorted({f["event"] for f in box.faults}),
                              "log": str(box.log_path)}
        return summary
    finally:
        source.release()
        for end in (trigger, listener):
            if end is not None:
                end.close()
        if box is not None:
            try:
                box.close()
            except SyncBoxError as exc:
                log.warning("closing the box: %s", exc)


def _record_triggered(trigger, name: str, path: str, run):
    """CaptureStart, run(), CaptureStop; a failing run() cancels the Nexus trial (best effort) and re-raises."""
    from capture.vicon_udp import ViconTriggerError

    trigger.start(name, database_path=path)
    try:
        res = run()
    except BaseException:
        try:
            trigger.stop(name, database_path=path, cancel=True)
        except ViconTriggerError as exc:
            log.warning("cancelling the Vicon capture: %s", exc)
        raise
    trigger.stop(name, database_path=path)
    return res


def _record_following(listener, timeout_s: float, run):
    """Wait for Nexus's start, run(stop_when) until its stop packet; returns (result, vicon summary)."""
    import threading

    t0, start = listener.wait_for("start", timeout_s)
    if start.delay_ms > 0:  # Nexus acts after its Delay; so do the cameras
        time.sleep(start.delay_ms / 1000.0)
    stopped, done, got = threading.Event(), threading.Event(), {}

    def watch():
        while not done.is_set():
            r = listener.receive(0.1)
            if r is not None and r[1].kind == "stop":
                got["stop"] = r
                stopped.set()
                return

    th = threading.Thread(target=watch, name="vicon-follow", daemon=True)
    th.start()
    try:
        res = run(stopped.is_set)
    finally:
        done.set()
        th.join(1.0)
    t1, stop = got.get("stop", (None, None))
    return res, {"mode": "follow", "port": listener.port, "name": start.name, "start_packet_id": start.packet_id,
                 "start_host_s": t0, "stop_packet_id": stop.packet_id if stop else None, "stop_host_s": t1,
                 "stopped_by": "vicon" if stop else "frames, seconds or end of input",
                 "stop_result": stop.result if stop else None, "log": str(listener.log.path)}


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
