"""`sportscap capture`: Acquisition: sync/trigger box, Vicon UDP trigger, reference cameras, ChArUco calibration,
paired export."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from commands._common import BodyModelOption, JsonOption, StoreOption, group
from core.text import plain

HELP = "Sync box, Vicon trigger, cameras, calibration, paired export."
app = group(HELP)


@app.command("simulate-box")
def simulate_box(
    rate: Annotated[Optional[float], typer.Option("--rate", help="Pulse rate, Hz (default: the library's 120.0).")] = None,
    drift_ppm: Annotated[Optional[float], typer.Option("--drift-ppm", help="Box clock drift vs the host, ppm (default: the library's 0.0).")] = None,
    offset: Annotated[Optional[float], typer.Option("--offset", help="Box clock at start, seconds (default: the library's 1000.0).")] = None,
    link: Annotated[Optional[Path], typer.Option("--link", help="Port name to create (a symlink to the pty).")] = None,
    disconnect_at: Annotated[Optional[int], typer.Option("--disconnect-at", help="Pull the cable after this pulse.")] = None,
    disconnect_for: Annotated[Optional[float], typer.Option("--disconnect-for", help="Outage length, seconds (default: the library's 1.0).")] = None,
    corrupt_every: Annotated[Optional[int], typer.Option("--corrupt-every", help="Bad checksum on every Nth line (0: never) (default: the library's 0).")] = None,
    drop_every: Annotated[Optional[int], typer.Option("--drop-every", help="Lose every Nth line (0: never) (default: the library's 0).")] = None,
) -> None:
    """Run a simulated sync box on a pty.

    Serves until Ctrl-C and prints the port to connect to.
    """
    from capture.actions import simulate_box as serve

    def report(sim, kind: str, *values: object) -> None:
        if kind == "ready":
            typer.echo(f"sync box simulator on {sim.link} (rate {sim.params.rate_hz:g} Hz, drift "
                       f"{sim.params.drift_ppm:g} ppm); Ctrl-C to stop")
        else:
            typer.echo(f"box sim: {kind} {' '.join(map(str, values))}")

    serve(link=link, report=report, rate_hz=rate, drift_ppm=drift_ppm, offset_s=offset, disconnect_at=disconnect_at,
          disconnect_for_s=disconnect_for, corrupt_every=corrupt_every, drop_every=drop_every)


@app.command("probe")
def probe(
    port: Annotated[str, typer.Argument(help="Serial port or pyserial URL of the box.")],
    seconds: Annotated[Optional[float], typer.Option("--seconds", help="How long to ping for the clock estimate (default: the library's 3.0).")] = None,
    log: Annotated[Optional[Path], typer.Option("--log", help="Sync log to append to.")] = None,
    as_json: JsonOption = False,
) -> None:
    """Check a sync box: handshake, status, clock.

    Estimates the clock offset and drift from PING round trips.
    """
    from capture.session import probe_box
    from core.options import given

    res = probe_box(port, log_path=log, **given(seconds=seconds))
    if as_json:
        typer.echo(json.dumps(res, indent=2))
        return
    for key, value in res.items():
        typer.echo(f"{key:<16} {plain(value)}")


@app.command("record")
def record(
    camera: Annotated[str, typer.Option("--camera", help="Camera index (0) or a video file.")],
    session: Annotated[Path, typer.Option("--session", help="Session folder to record into.")],
    box: Annotated[Optional[str], typer.Option("--box", help="Sync box port: ARM/START it and stamp its pulses.")] = None,
    frames: Annotated[Optional[int], typer.Option("--frames", help="Stop after N frames.")] = None,
    seconds: Annotated[Optional[float], typer.Option("--seconds", help="Stop after S seconds.")] = None,
    codec: Annotated[Optional[str], typer.Option("--codec", help="MJPG (AVI) or mp4v (MP4) (default: the library's MJPG).")] = None,
    rate: Annotated[Optional[float], typer.Option("--rate", help="Pulse rate to ARM the box with, Hz.")] = None,
    pace: Annotated[Optional[bool], typer.Option("--pace/--no-pace", help="Read a file at its fps (default for files).")] = None,
    vicon: Annotated[Optional[str], typer.Option("--vicon", help="Start/stop Nexus over UDP at HOST:PORT (e.g. 255.255.255.255:30).")] = None,
    vicon_name: Annotated[Optional[str], typer.Option("--vicon-name", help="Nexus trial name (default: the session folder's name).")] = None,
    vicon_path: Annotated[Optional[str], typer.Option("--vicon-path", help="Nexus database folder for the trial (default: none).")] = None,
    follow_vicon: Annotated[Optional[int], typer.Option("--follow-vicon", help="UDP port: record from Nexus's capture start to its stop.")] = None,
    follow_timeout: Annotated[Optional[float], typer.Option("--follow-timeout", help="Seconds to wait for Nexus's start (default: the library's 60.0).")] = None,
    as_json: JsonOption = False,
) -> None:
    """Record a reference camera into a session.

    Writes the video and per-frame stamps; with --box, ARMs/STARTs the sync box and stamps its pulses;
    with --vicon, starts and stops the Nexus capture; with --follow-vicon, follows one started in Nexus.
    Without --frames/--seconds a live camera records until Ctrl-C (the take is kept; twice aborts).
    """
    from capture.session import record_session
    from core.options import given

    res = record_session(camera, session, box_port=box, frames=frames, duration_s=seconds, rate_hz=rate, pace=pace,
                         vicon=vicon, vicon_name=vicon_name, follow_vicon=follow_vicon,
                         **given(codec=codec, vicon_path=vicon_path, follow_timeout_s=follow_timeout))
    if as_json:
        typer.echo(json.dumps(res, indent=2))
        return
    typer.echo(f"recorded {res['frames']} frames to {res['video']} ({res['fps']:g} fps)"
               + (", stopped with Ctrl-C" if res.get("interrupted") else ""))
    typer.echo(f"dropped frames: {res['dropped']['n_dropped']} in {len(res['dropped']['gaps'])} gap(s)")
    if res.get("box"):
        b = res["box"]
        typer.echo(f"box: {b['pulses']} pulses, drift {b['drift_ppm']:.1f} ppm, faults {plain(b['faults'])}")
    if res.get("vicon"):
        v = res["vicon"]
        if v["mode"] == "trigger":
            typer.echo(f"vicon: sent start/stop of trial {v['name']!r} to {v['to']} (packets {v['start_packet_id']}, "
                       f"{v['stop_packet_id']}); log {v['log']}")
        else:
            typer.echo(f"vicon: followed trial {v['name']!r} from port {v['port']}; stopped by {v['stopped_by']}; "
                       f"log {v['log']}")


@app.command("calibrate")
def calibrate(
    images: Annotated[Path, typer.Argument(help="Folder of images, one image, or a video of the board.")],
    board: Annotated[str, typer.Option("--board", help="COLSxROWS:SQUARE_M:MARKER_M:DICT, e.g. 7x5:0.04:0.03:DICT_5X5_100.")],
    out: Annotated[Path, typer.Option("--out", help="Camera file to write (camera.json).")],
    max_rms: Annotated[Optional[float], typer.Option("--max-rms", help="Refuse a calibration with a larger RMS error, px (default: the library's 1.0).")] = None,
    step: Annotated[Optional[int], typer.Option("--step", help="Use every Nth video frame / image (default: the library's 1).")] = None,
    points: Annotated[Optional[Path], typer.Option("--world-points", help="CSV u,v,x,y,z (px, metres world Y up): also solve the pose.")] = None,
    as_json: JsonOption = False,
) -> None:
    """Calibrate a camera from ChArUco views.

    Refused over --max-rms; with --world-points also the camera -> mocap world pose.
    """
    from capture.session import calibrate_camera
    from core.options import given

    res = calibrate_camera(images, board, out, world_points=points, **given(max_rms_px=max_rms, step=step))
    if as_json:
        typer.echo(json.dumps(res, indent=2))
        return
    typer.echo(f"calibrated from {res['n_views']} views ({res['skipped']} skipped): RMS {res['rms_px']:.3f} px")
    typer.echo(f"fx {res['K'][0][0]:.2f} fy {res['K'][1][1]:.2f} cx {res['K'][0][2]:.2f} cy {res['K'][1][2]:.2f}")
    if "extrinsics" in res:
        e = res["extrinsics"]
        typer.echo(f"pose from {e['n_points']} points: {e['rms_px']:.2f} px RMS, {e['residual_mm']:.1f} mm RMS")
    typer.echo(f"wrote {out}")


@app.command("pose")
def pose(
    camera_file: Annotated[Path, typer.Argument(help="camera.json with intrinsics.")],
    points: Annotated[Path, typer.Option("--points", help="CSV u,v,x,y,z: pixels and mocap world metres (Y up).")],
    out: Annotated[Optional[Path], typer.Option("--out", help="Camera file to write (default: update in place).")] = None,
) -> None:
    """Pose a camera in the mocap world (PnP).

    From points seen by both systems; reports the residual in px and mm.
    """
    from capture.session import pose_camera

    e = pose_camera(camera_file, points, out or camera_file)
    typer.echo(f"pose from {e['n_points']} points: {e['rms_px']:.2f} px RMS (max {e['max_px']:.2f}), "
               f"{e['residual_mm']:.1f} mm RMS (max {e['max_mm']:.1f}); wrote {out or camera_file}")


@app.command("align")
def align(
    session: Annotated[Path, typer.Argument(help="Recorded session folder (sync.jsonl + frames.csv).")],
    first_pulse: Annotated[Optional[int], typer.Option("--first-pulse", help="Pulse that exposes mocap frame 0 (default: the library's 1).")] = None,
    per_pulse: Annotated[Optional[int], typer.Option("--mocap-frames-per-pulse", help="Mocap frames per box pulse (default: the library's 1).")] = None,
    as_json: JsonOption = False,
) -> None:
    """Map video frames to mocap frames.

    Fractional mocap frame per video frame from the sync log; writes SESSION/alignment.csv.
    """
    from capture.actions import align as run_align

    res = run_align(session, first_pulse=first_pulse, mocap_frames_per_pulse=per_pulse)
    s, path = res.summary, res.path
    if as_json:
        typer.echo(json.dumps(res.to_dict(), indent=2))
        return
    typer.echo(f"{s['frames_in_capture']}/{s['frames']} frames inside the capture, mocap frames "
               f"{s['mocap_frames'][0]:.2f}..{s['mocap_frames'][1]:.2f}" if s["mocap_frames"] else
               f"0/{s['frames']} frames inside the capture")
    typer.echo(f"pulses {s['n_pulses']} at {s['pulse_rate_hz']:.4f} Hz (box clock), drift {s['drift_ppm']:.1f} ppm, "
               f"faults {plain(s['faults'])}")
    typer.echo(f"wrote {path}")


@app.command("export-pairs")
def export_pairs(
    session: Annotated[Path, typer.Argument(help="Recorded session folder (video, frames.csv, sync.jsonl).")],
    out: Annotated[Path, typer.Option("--out", help="Dataset folder to write (pairs.h5).")],
    fit: Annotated[Optional[str], typer.Option("--fit", help="Fit id in the store.")] = None,
    trial: Annotated[Optional[str], typer.Option("--trial", help="Trial id: its latest fit.")] = None,
    camera: Annotated[Optional[Path], typer.Option("--camera", help="Posed camera file (default SESSION/camera.json).")] = None,
    labels: Annotated[Optional[Path], typer.Option("--labels", help="Sub-motion file (CSV/JSON start,end,label in frames, end inclusive; default: the trial's annotation in the store).")] = None,
    crop: Annotated[Optional[int], typer.Option("--crop", help="Crop side, pixels (default: the library's 256).")] = None,
    every: Annotated[Optional[int], typer.Option("--every", help="Use every Nth video frame (default: the library's 1).")] = None,
    first_pulse: Annotated[Optional[int], typer.Option("--first-pulse", help="Pulse that exposes mocap frame 0 (default: the library's 1).")] = None,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing dataset.")] = False,
    store: StoreOption = None,
    body_model: BodyModelOption = "default",
) -> None:
    """Export image/3D-pose pairs for the trainer.

    Every video frame with a fit: crop, SMPL parameters, BODY_25 2D/3D joints, visibility, sub-motion.
    """
    from pairs.actions import export_from_store

    res = export_from_store(session, out, fit_id=fit, trial_id=trial, camera=camera, labels=labels, store=store,
                            body_model=body_model, crop_size=crop, every=every, first_pulse=first_pulse,
                            overwrite=overwrite)
    typer.echo(f"wrote {res.n_pairs} pairs to {res.path} ({res.n_outside_capture} frames outside the capture, "
               f"{res.n_without_fit} without a fit; {100 * res.visible_fraction:.0f}% of keypoints visible)")


@app.command("vicon")
def vicon(
    action: Annotated[str, typer.Argument(help="start or stop.")],
    name: Annotated[str, typer.Option("--name", help="Nexus trial name.")],
    to: Annotated[Optional[str], typer.Option("--to", help="HOST:PORT Nexus listens on (default: the library's 255.255.255.255:30).")] = None,
    path: Annotated[Optional[str], typer.Option("--path", help="Nexus database folder for the trial (default: none).")] = None,
    delay_ms: Annotated[Optional[int], typer.Option("--delay-ms", help="Nexus acts after this delay (default: the library's 0).")] = None,
    cancel: Annotated[bool, typer.Option("--cancel", help="stop: discard the trial (RESULT=CANCEL).")] = False,
    log: Annotated[Optional[Path], typer.Option("--log", help="JSON-lines log to append the packet to.")] = None,
    as_json: JsonOption = False,
) -> None:
    """Start or stop a Vicon Nexus capture.

    Sends Nexus's UDP remote-trigger packet (CaptureStart / CaptureStop).
    """
    from capture.actions import send_vicon

    sent = send_vicon(action, name=name, to=to, path=path, delay_ms=delay_ms, cancel=cancel, log=log)
    if as_json:
        typer.echo(json.dumps(sent.to_dict(), indent=2))
        return
    typer.echo(f"sent {action} of trial {name!r} to {sent.to} (packet id {sent.packet.packet_id})")


@app.command("vicon-listen")
def vicon_listen(
    port: Annotated[Optional[int], typer.Option("--port", help="UDP port Nexus sends its announcements to (default: the library's 30).")] = None,
    seconds: Annotated[Optional[float], typer.Option("--seconds", help="Listen this long (default: the library's 30.0).")] = None,
    count: Annotated[Optional[int], typer.Option("--count", help="Stop after N packets.")] = None,
    log: Annotated[Optional[Path], typer.Option("--log", help="JSON-lines log to append the packets to.")] = None,
    as_json: JsonOption = False,
) -> None:
    """Print the capture packets Nexus sends.

    Shows each start/stop packet that arrives on the port: a check of Nexus's settings and the network path.
    """
    from capture.actions import listen_vicon
    from core.options import given

    def show(p) -> None:
        typer.echo(f"{p.kind:<5} trial {p.name!r} packet {p.packet_id} delay {p.delay_ms} ms"
                   + (f" result {p.result}" if p.kind == "stop" else "")
                   + (f" from {p.host_name}" if p.host_name else ""))

    heard = listen_vicon(count=count, log=log, on_packet=None if as_json else show, **given(port=port, seconds=seconds))
    if as_json:
        typer.echo(json.dumps(heard.to_dict(), indent=2))
    elif not heard.packets:
        typer.echo(f"no trigger packet on UDP port {heard.port} in {heard.seconds:g} s ({heard.rejected} malformed)")


def register(root: typer.Typer, name: str) -> None:
    root.add_typer(app, name=name, help=HELP)
