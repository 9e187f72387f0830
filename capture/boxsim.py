"""A simulated sync/trigger box: protocol v1 on a pseudo-terminal, with clock drift and injectable faults.

`BoxCore` is the box's firmware as a pure state machine (lines in, lines out, time passed in); `PtyBox`
serves it on a pty from a child process (`serve_forever` in the current one). The host opens `PtyBox.port` (a symlink to the current pty slave, the
way `/dev/serial/by-id/...` names a USB adapter) with pyserial. A simulated disconnect closes the pty
master (the host's reads fail), waits, then makes a fresh pty and re-points the symlink; the box keeps
counting pulses meanwhile, as a real box with a pulled cable does.

The box clock: `device_s = offset_s + (1 + drift_ppm * 1e-6) * (host_s - t0)`; pulses are exactly
regular in device time (`1 / rate_hz`), so in host time they come every `1 / (rate_hz * (1 + drift))`.
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
import tty
from dataclasses import dataclass, field
from pathlib import Path

from capture.errors import ProtocolError
from capture.protocol import PROTOCOL_VERSION, format_line, make_message, parse_line

log = logging.getLogger(__name__)

FIRMWARE = "sim-1.0"


@dataclass(frozen=True)
class FaultPlan:
    """Faults to inject. Counts are of box->host lines (1-based) unless named for pulses."""

    disconnect_at_pulse: int | None = None   # close the link right after this pulse ...
    disconnect_for_s: float = 1.0            # ... for this long, then come back on a new pty
    corrupt_every: int = 0                   # flip the checksum of every Nth line (0: never)
    drop_every: int = 0                      # silently lose every Nth line (its seq number is used up)


@dataclass
class BoxCore:
    """The box firmware. Feed it host lines with `handle`, advance time with `tick`; both return wire lines."""

    rate_hz: float = 120.0
    drift_ppm: float = 0.0
    offset_s: float = 1000.0
    t0: float = 0.0
    box_id: str = "SIM0001"
    faults: FaultPlan = field(default_factory=FaultPlan)
    state: str = "IDLE"
    report_every: int = 1
    pulses: int = 0
    start_device_s: float = 0.0
    _seq: int = 0
    _lines: int = 0

    def device_time(self, host_s: float) -> float:
        """Ground truth: the box's clock (s) at host monotonic time `host_s`."""
        return self.offset_s + (1.0 + self.drift_ppm * 1e-6) * (host_s - self.t0)

    def host_time(self, device_s: float) -> float:
        return self.t0 + (device_s - self.offset_s) / (1.0 + self.drift_ppm * 1e-6)

    def next_pulse_host_time(self) -> float | None:
        if self.state != "RUNNING":
            return None
        return self.host_time(self.start_device_s + self.pulses / self.rate_hz)

    def _emit(self, verb: str, **fields: object) -> list[bytes]:
        self._lines += 1
        line = format_line(make_message(self._seq, verb, **fields))
        self._seq = (self._seq + 1) % 65536
        n = self._lines
        if self.faults.drop_every and n % self.faults.drop_every == 0:
            return []
        if self.faults.corrupt_every and n % self.faults.corrupt_every == 0:
            star = line.rindex(b"*")
            bad = (int(line[star + 1:star + 3], 16) ^ 0x5A) & 0xFF
            line = line[:star + 1] + f"{bad:02X}".encode() + b"\r\n"
        return [line]

    @staticmethod
    def _us(device_s: float) -> int:
        return int(round(device_s * 1e6))

    def boot(self, now: float) -> list[bytes]:
        return self._emit("BOOT", fw=FIRMWARE, t=self._us(self.device_time(now)), proto=PROTOCOL_VERSION)

    def handle(self, raw: bytes, now: float) -> list[bytes]:
        """Answer one host line received at host time `now`."""
        try:
            msg = parse_line(raw)
        except ProtocolError as exc:
            log.debug("box sim rejects %r: %s", raw, exc)
            return self._emit("ERROR", code="BAD_LINE")
        t = self._us(self.device_time(now))

        def ack(**f: object) -> list[bytes]:
            return self._emit("ACK", re=msg.seq, cmd=msg.verb, **f)

        def nak(code: str) -> list[bytes]:
            return self._emit("NAK", re=msg.seq, cmd=msg.verb, code=code, state=self.state)

        v = msg.verb
        if v == "HELLO":
            if msg.get_int("proto") != PROTOCOL_VERSION:
                return nak("BAD_VERSION")
            return ack(proto=PROTOCOL_VERSION, fw=FIRMWARE, id=self.box_id, t=t, state=self.state,
                       n=self.pulses, rate=float(self.rate_hz))
        if v == "PING":
            return ack(t=t)
        if v == "STATUS":
            return ack(state=self.state, n=self.pulses, t=t, rate=float(self.rate_hz))
        if v == "ARM":
            if self.state == "RUNNING":
                return nak("BAD_STATE")
            try:
                rate = float(msg.fields.get("rate", self.rate_hz))
                every = int(msg.fields.get("report", self.report_every))
            except ValueError:
                return nak("BAD_ARGS")
            if not (0 < rate <= 2000 and every >= 1):
                return nak("BAD_ARGS")
            self.rate_hz, self.report_every, self.state = rate, every, "ARMED"
            return ack(state="ARMED", rate=rate, report=every)
        if v == "START":
            if self.state != "ARMED":
                return nak("BAD_STATE")
            self.state, self.pulses = "RUNNING", 0
            self.start_device_s = self.device_time(now)
            return ack(state="RUNNING", t=self._us(self.start_device_s))
        if v == "STOP":
            if self.state != "RUNNING":
                return nak("BAD_STATE")
            self.state = "IDLE"
            return ack(state="IDLE", n=self.pulses, t=t)
        if v == "DISARM":
            if self.state == "RUNNING":
                return nak("BAD_STATE")
            self.state = "IDLE"
            return ack(state="IDLE")
        return self._emit("NAK", re=msg.seq, cmd=v, code="UNKNOWN")  # a box message sent to the box

    def tick(self, now: float) -> tuple[list[bytes], list[int]]:
        """Pulses due by host time `now`: (lines to send, pulse numbers fired)."""
        out: list[bytes] = []
        fired: list[int] = []
        while self.state == "RUNNING":
            t_next = self.start_device_s + self.pulses / self.rate_hz
            if self.host_time(t_next) > now:
                break
            self.pulses += 1
            fired.append(self.pulses)
            if (self.pulses - 1) % self.report_every == 0:
                out += self._emit("PULSE", n=self.pulses, t=self._us(t_next))
        return out, fired


@dataclass(frozen=True)
class BoxParams:
    rate_hz: float = 120.0
    drift_ppm: float = 0.0
    offset_s: float = 1000.0
    t0: float = 0.0
    faults: FaultPlan = FaultPlan()


class _PtyServer:
    """The serving loop: owns the pty pair and the `BoxCore`; reports facts through `report(kind, *values)`."""

    def __init__(self, params: BoxParams, link: str, report):
        self.core = BoxCore(rate_hz=params.rate_hz, drift_ppm=params.drift_ppm, offset_s=params.offset_s,
                            t0=params.t0, faults=params.faults)
        self.link = link
        self.report = report
        self._master = self._slave = -1

    def _open_pty(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no CR/LF translation: the host sees bytes as sent
        tmp = self.link + ".new"
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        os.symlink(os.ttyname(self._slave), tmp)
        os.replace(tmp, self.link)  # re-pointed atomically: the host never sees a missing name mid-swap

    def _close_pty(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = -1

    def _send(self, lines: list[bytes]) -> None:
        for line in lines:
            try:
                os.write(self._master, line)
            except OSError as exc:  # buffer full with nobody reading: the line is lost, as on a wire
                log.debug("box sim write failed: %s", exc)

    def serve(self, should_stop) -> None:
        self._open_pty()
        self.report("ready", self.link)
        buf = b""
        plan = self.core.faults
        self._send(self.core.boot(time.monotonic()))
        try:
            while not should_stop():
                now = time.monotonic()
                due = self.core.next_pulse_host_time()
                wait = 0.05 if due is None else min(0.05, max(0.0, due - now))
                ready, _, _ = select.select([self._master], [], [], wait)
                if ready:
                    try:
                        buf += os.read(self._master, 4096)
                    except OSError:
                        pass
                    while b"\n" in buf:
                        line, buf = buf.split(b"\n", 1)
                        was = self.core.state
                        self._send(self.core.handle(line, time.monotonic()))
                        if was != "RUNNING" and self.core.state == "RUNNING":
                            self.report("start", self.core.start_device_s)
                lines, fired = self.core.tick(time.monotonic())
                self._send(lines)
                if plan.disconnect_at_pulse is not None and plan.disconnect_at_pulse in fired:
                    self._disconnect(plan.disconnect_for_s, should_stop)
                    buf = b""
        finally:
            self._close_pty()

    def _disconnect(self, seconds: float, should_stop) -> None:
        """Pull the cable: drop the pty, keep the box counting, come back on a new pty."""
        down = time.monotonic()
        self._close_pty()
        end = down + seconds
        while not should_stop() and time.monotonic() < end:
            self.core.tick(time.monotonic())  # pulses fire, their lines are lost
            time.sleep(0.002)
        self._open_pty()
        self.report("disconnect", down, time.monotonic())


class PtyBox:
    """Serve a `BoxCore` on a pseudo-terminal from a child process. Use as a context manager.

    A separate process, like a real box: in-process, the GIL would add milliseconds of wandering latency
    between the box and the driver's reader thread, which is not what a lab sees. The child is
    `python -m capture.boxsim PARAMS_JSON LINK`; it reports facts as JSON lines on its stdout and stops on
    SIGTERM. `port` is a stable path (a symlink to the live pty slave) to hand to pyserial / the driver.
    Ground truth for tests: `device_time(host_s)`, `start_device_s` (box time of the last START),
    `disconnects` [(host time down, host time up)].
    """

    def __init__(self, *, rate_hz: float = 120.0, drift_ppm: float = 0.0, offset_s: float = 1000.0,
                 faults: FaultPlan = FaultPlan(), link: str | Path | None = None):
        self.params = BoxParams(rate_hz, drift_ppm, offset_s, time.monotonic(), faults)
        self._truth = BoxCore(rate_hz=rate_hz, drift_ppm=drift_ppm, offset_s=offset_s, t0=self.params.t0)
        self._tmpdir = None
        if link is None:
            self._tmpdir = tempfile.TemporaryDirectory(prefix="sportscap-box-")
            link = Path(self._tmpdir.name) / "box"
        self.port = str(link)
        self._proc: subprocess.Popen | None = None
        self._reports: list[list] = []
        self._ready = threading.Event()
        self._reader: threading.Thread | None = None

    def start(self, timeout_s: float = 20.0) -> "PtyBox":
        p = self.params
        blob = json.dumps({"rate_hz": p.rate_hz, "drift_ppm": p.drift_ppm, "offset_s": p.offset_s, "t0": p.t0,
                           "faults": dataclasses.asdict(p.faults)})
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[1])
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self._proc = subprocess.Popen([sys.executable, "-m", "capture.boxsim", blob, self.port],
                                      stdout=subprocess.PIPE, text=True, env=env)
        self._reader = threading.Thread(target=self._collect, name="boxsim-reports", daemon=True)
        self._reader.start()
        if not self._ready.wait(timeout_s):
            self.stop()
            raise RuntimeError(f"box simulator did not report ready within {timeout_s} s")
        return self

    def _collect(self) -> None:
        for line in self._proc.stdout:
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            self._reports.append(rec)
            if rec[0] == "ready":
                self._ready.set()

    @property
    def disconnects(self) -> list[tuple[float, float]]:
        return [(r[1], r[2]) for r in list(self._reports) if r[0] == "disconnect"]

    @property
    def start_device_s(self) -> float | None:
        starts = [r[1] for r in list(self._reports) if r[0] == "start"]
        return starts[-1] if starts else None

    def device_time(self, host_s: float) -> float:
        """Ground truth: the box's clock (s) at host monotonic time `host_s`."""
        return self._truth.device_time(host_s)

    def stop(self) -> None:
        if self._proc is not None:
            if self._proc.poll() is None:
                self._proc.send_signal(signal.SIGTERM)
                try:
                    self._proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    self._proc.kill()
                    self._proc.wait(timeout=5)
            if self._reader is not None:
                self._reader.join(timeout=2)
            self._proc.stdout.close()
            self._proc = None
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.port)
        if self._tmpdir is not None:
            self._tmpdir.cleanup()
            self._tmpdir = None

    def __enter__(self) -> "PtyBox":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def serve_forever(params: BoxParams, link: str, should_stop, report=None) -> None:
    """Serve a box on a pty at `link` in this process until `should_stop()` (for `capture simulate-box`)."""
    _PtyServer(params, link, report or (lambda kind, *v: log.info("box sim: %s %s", kind, v))).serve(should_stop)


def _main(argv: list[str]) -> int:
    """Child-process entry: `python -m capture.boxsim PARAMS_JSON LINK`; reports JSON lines, stops on SIGTERM."""
    d = json.loads(argv[0])
    params = BoxParams(d["rate_hz"], d["drift_ppm"], d["offset_s"], d["t0"], FaultPlan(**d["faults"]))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())

    def report(kind: str, *values: object) -> None:
        sys.stdout.write(json.dumps([kind, *values]) + "\n")  # the parent reads these lines
        sys.stdout.flush()

    _PtyServer(params, argv[1], report).serve(stop.is_set)
    return 0


__all__ = ["BoxCore", "BoxParams", "FaultPlan", "FIRMWARE", "PtyBox", "serve_forever"]


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
