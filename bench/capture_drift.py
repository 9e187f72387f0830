"""Clock drift/offset estimation against the simulated box on a pty, over a longer capture than the tests.

    python bench/capture_drift.py [--seconds 30] [--drift-ppm 100] [--rate 120] [--runs 2]

Prints, per run, the estimated drift vs the truth (ppm), the offset error (us, from PING round trips) and
the alignment error a 30 fps camera would get (mocap frames). The host here is shared and loaded, so the
pty latency floor wanders by tens of microseconds; the error shrinks with the capture length.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from capture.boxsim import PtyBox  # noqa: E402
from capture.syncbox import SyncBox  # noqa: E402


def run(seconds: float, drift: float, rate: float, folder: Path) -> dict:
    with PtyBox(rate_hz=rate, drift_ppm=drift, offset_s=321.0) as sim:
        with SyncBox(sim.port, log_path=folder / "sync.jsonl") as box:
            box.arm(rate_hz=rate)
            box.start()
            end = time.monotonic() + seconds
            frames = []
            while time.monotonic() < end:
                time.sleep(0.2)
                box.ping()
                frames.append(time.monotonic())
            box.stop()
            fit = box.clock_fit()
        start = sim.start_device_s
        h = np.array(frames)
        truth = (np.array([sim.device_time(x) for x in h]) - start) * rate
        sync = box.sync_log()
        period = np.polyfit(sync.pulse_n, sync.pulse_device_s, 1)[0]
        est = (fit.host_to_device(h) - start) / period
        return {"drift_err_ppm": fit.drift_ppm - drift, "offset_err_us": (sim.device_time(fit.host_ref_s) - fit.device_ref_s) * 1e6,
                "align_err_frames": float(np.abs(est - truth).max()), "pulses": int(sync.pulse_n.size),
                "residual_rms_us": fit.residual_rms_us}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--drift-ppm", type=float, default=100.0)
    ap.add_argument("--rate", type=float, default=120.0)
    ap.add_argument("--runs", type=int, default=2)
    a = ap.parse_args()
    for i in range(a.runs):
        with tempfile.TemporaryDirectory() as d:
            r = run(a.seconds, a.drift_ppm, a.rate, Path(d))
        print(f"run {i + 1}: {a.seconds:g} s at {a.rate:g} Hz, truth {a.drift_ppm:g} ppm: drift error "
              f"{r['drift_err_ppm']:+.2f} ppm, offset error {r['offset_err_us']:+.0f} us, envelope residual "
              f"{r['residual_rms_us']:.0f} us RMS, alignment error max {r['align_err_frames']:.4f} mocap frames "
              f"({r['pulses']} pulses)")


if __name__ == "__main__":
    main()
