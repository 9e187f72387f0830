"""`capture probe` and `capture record --box` against the simulated box with corrupted lines.

    python bench/syncbox_errors.py [--runs 10] [--every 5,10,50] [--probe-seconds 3] [--only probe|record]

For each "1 bad line in N" (the simulator's `FaultPlan(corrupt_every=N)`: the checksum of every Nth line the
box sends is flipped, replies and pulses alike) and each command, runs the CLI in-process `--runs` times,
each against a fresh simulated box, and prints: the success rate, the error lines of the failures (port
names and numbers blanked), tracebacks (exceptions escaping `cli.main`), and the box's state after each
failure. The state is read by this script itself over the pty (its own STATUS, retried until a reply with a
good checksum comes back), not through the driver under test. `record` records a 30-frame 30 fps file
(paced: 1 s) with the box ARMed at 120 Hz.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import re
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cli  # noqa: E402
from capture.boxsim import FaultPlan, PtyBox  # noqa: E402
from capture.errors import ProtocolError  # noqa: E402
from capture.protocol import format_line, make_message, parse_line  # noqa: E402


def box_state(port: str, tries: int = 20) -> str:
    """The box's state from our own STATUS, resent until an ACK with a good checksum answers it."""
    import serial

    with serial.serial_for_url(port, baudrate=115200, timeout=0.05) as ser:
        for i in range(tries):
            seq = 60000 + i
            ser.write(format_line(make_message(seq, "STATUS")))
            ser.flush()
            buf, end = b"", time.monotonic() + 1.0
            while time.monotonic() < end:
                buf += ser.read(max(1, ser.in_waiting or 0))
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    try:
                        msg = parse_line(line)
                    except ProtocolError:
                        continue
                    if msg.verb == "ACK" and msg.get("cmd") == "STATUS" and msg.get("re") == str(seq):
                        return msg.get("state") or "?"
    return "unknown (no good STATUS reply)"


def _video(path: Path, n: int = 30, fps: float = 30.0) -> Path:
    import cv2
    import numpy as np

    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (64, 48))
    for i in range(n):
        w.write(np.full((48, 64, 3), (i * 8) % 256, np.uint8))
    w.release()
    return path


def _blank(text: str, port: str) -> str:
    return re.sub(r"\d+(\.\d+)?", "#", text.replace(port, "<port>"))


def one_run(kind: str, every: int, folder: Path, video: Path, probe_s: float) -> dict:
    with PtyBox(rate_hz=120, faults=FaultPlan(corrupt_every=every)) as sim:
        argv = (["capture", "probe", sim.port, "--seconds", str(probe_s)] if kind == "probe" else
                ["capture", "record", "--camera", str(video), "--session", str(folder), "--box", sim.port])
        out, err = io.StringIO(), io.StringIO()
        t0 = time.monotonic()
        traceback = None
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = cli.main(argv)
            except Exception as exc:  # a traceback the CLI let through
                rc, traceback = -1, f"{type(exc).__name__}: {exc}"
        wall = time.monotonic() - t0
        state = box_state(sim.port) if rc != 0 else None
        errs = [ln for ln in err.getvalue().splitlines() if ln.startswith("sportscap: error:")]
        return {"rc": rc, "wall_s": wall, "state": state, "traceback": traceback,
                "error": _blank(errs[-1], sim.port) if errs else None}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--every", default="5,10,50", help="comma-separated N of '1 bad line in N'")
    ap.add_argument("--probe-seconds", type=float, default=3.0, help="probe's --seconds (the CLI default: 3)")
    ap.add_argument("--only", choices=("probe", "record"), default=None)
    args = ap.parse_args()
    kinds = [args.only] if args.only else ["probe", "record"]
    with tempfile.TemporaryDirectory(prefix="bench-syncbox-") as tmp:
        tmp = Path(tmp)
        video = _video(tmp / "in.avi")
        print(f"{'command':<8} {'bad 1 in':>8} {'ok':>7} {'s/run':>6}  box state after a failure; errors")
        for kind in kinds:
            for every in (int(x) for x in args.every.split(",")):
                res = [one_run(kind, every, tmp / f"{kind}-{every}-{i}", video, args.probe_seconds)
                       for i in range(args.runs)]
                ok = sum(r["rc"] == 0 for r in res)
                states = Counter(r["state"] for r in res if r["rc"] != 0)
                errors = Counter(r["error"] or r["traceback"] or f"rc {r['rc']}" for r in res if r["rc"] != 0)
                tracebacks = sum(r["traceback"] is not None for r in res)
                wall = sum(r["wall_s"] for r in res) / len(res)
                print(f"{kind:<8} {every:>8} {ok:>3}/{len(res):<3} {wall:>6.2f}  states {dict(states) or '-'}; "
                      f"tracebacks {tracebacks}")
                for text, count in errors.most_common():
                    print(f"{'':>34}{count} x {text}")
                sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
