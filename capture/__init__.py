"""Acquisition of a capture session: sync/trigger box, reference cameras, calibration, frame alignment.

Modules: `protocol` (box line protocol v1), `syncbox` (driver), `boxsim` (simulated box on a pty),
`synclog` (the append-only sync log), `clock` (offset/drift fit), `camera` (recording, frame stamps,
dropped frames), `calibration` (ChArUco intrinsics, PnP extrinsics, camera.json), `synthetic` (rendered
board views for tests), `align` (video frame -> mocap frame), `vicon_udp` (Vicon Nexus remote trigger over
UDP), `session` (what the CLI calls). The paired dataset is the `pairs` stage's. Names are imported on first
use so `import capture` stays light.
"""
from __future__ import annotations

from core.lazy import lazy_getattr

_LAZY = {
    "Message": "capture.protocol", "parse_line": "capture.protocol", "format_line": "capture.protocol",
    "make_message": "capture.protocol", "PROTOCOL_VERSION": "capture.protocol",
    "SyncBox": "capture.syncbox", "ReconnectPolicy": "capture.syncbox", "BoxInfo": "capture.syncbox",
    "PtyBox": "capture.boxsim", "BoxCore": "capture.boxsim", "FaultPlan": "capture.boxsim",
    "SyncLog": "capture.synclog", "load_sync_log": "capture.synclog",
    "ClockFit": "capture.clock", "fit_clock": "capture.clock",
    "record": "capture.camera", "OpenCVSource": "capture.camera", "detect_dropped_frames": "capture.camera",
    "load_stamps": "capture.camera", "FrameStamps": "capture.camera",
    "BoardSpec": "capture.calibration", "CameraModel": "capture.calibration",
    "calibrate_intrinsics": "capture.calibration", "solve_extrinsics": "capture.calibration",
    "extrinsics_from_board": "capture.calibration",
    "FrameAlignment": "capture.align", "align_frames": "capture.align", "align_session": "capture.align",
    "ViconTrigger": "capture.vicon_udp", "ViconListener": "capture.vicon_udp", "TriggerPacket": "capture.vicon_udp",
}

__all__ = sorted(_LAZY)


__getattr__ = lazy_getattr(__name__, _LAZY)
