"""Driver for the sync/trigger box (protocol v1, docs/sync-box-protocol.md) over pyserial.

A background reader thread owns the port: it timestamps every received line with the host monotonic
clock, logs it (`capture.synclog.EventLog`, flushed per line), dispatches replies to waiting commands and
keeps the pulse record. When the link fails (a read raises: cable pulled, box reset, pty closed) it logs a
`disconnect`, reopens the same port name with exponential backoff (`ReconnectPolicy`), re-handshakes
(HELLO) and asks STATUS; lines lost meanwhile show up as `seq_gap`/`pulse_gap` faults. Nothing already
logged is touched. Commands block until their ACK (or raise `SyncBoxError` on NAK/timeout).

Any pyserial URL works as `port`: a device (`/dev/ttyACM0`), a pty path from the simulator, `loop://`.
"""
from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from capture.clock import ClockFit
from capture.errors import BoxDisconnectedError, ProtocolError, SyncBoxError
from capture.protocol import PROTOCOL_VERSION, Message, format_line, make_message, parse_line, seq_gap
from capture.realtime import hold_gc, release_gc
from capture.synclog import EventLog, SyncLog, sync_log_from_records
from core.version import __version__

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReconnectPolicy:
    """Exponential backoff: waits initial, initial*factor, ... capped at max, for `attempts` tries."""

    attempts: int = 8
    initial_delay_s: float = 0.05
    max_delay_s: float = 2.0
    factor: float = 2.0

    def delays(self) -> list[float]:
        return [min(self.max_delay_s, self.initial_delay_s * self.factor ** i) for i in range(self.attempts)]


@dataclass(frozen=True)
class BoxInfo:
    box_id: str
    firmware: str
    protocol: int
    rate_hz: float | None
    state: str | None


@dataclass(frozen=True)
class PingSample:
    host_send_s: float
    host_recv_s: float
    device_s: float

    @property
    def rtt_s(self) -> float:
        return self.host_recv_s - self.host_send_s


@dataclass(frozen=True)
class PulseRecord:
    n: int            # pulse count since START
    device_s: float   # box time of the pulse
    host_s: float     # host monotonic time the line arrived
    epoch: int


def _guard_modem_line(ser: object, name: str, value: bool) -> None:
    """Set DTR/RTS where the port has them; a pty raises OSError(ENOTTY), some adapters ValueError."""
    try:
        setattr(ser, name, value)
    except (OSError, ValueError, AttributeError) as exc:
        log.debug("cannot set %s on %s: %s", name, getattr(ser, "port", "?"), exc)


def _default_factory(port: str, baudrate: int, timeout: float):
    import serial

    return serial.serial_for_url(port, baudrate=baudrate, timeout=timeout, write_timeout=1.0)


class SyncBox:
    """Connection to one box. `open()` (or `with`) connects and handshakes; `close()` ends it."""

    def __init__(self, port: str, *, log_path: str | Path, baudrate: int = 115200, timeout_s: float = 1.0,
                 reconnect: ReconnectPolicy = ReconnectPolicy(), clock: Callable[[], float] = time.monotonic,
                 serial_factory: Callable = _default_factory):
        self.port = port
        self.baudrate = baudrate
        self.timeout_s = timeout_s
        self.reconnect = reconnect
        self._clock = clock
        self._factory = serial_factory
        self.log = EventLog(log_path)
        self.log_path = Path(log_path)
        self._ser = None
        self._seq = 0
        self._write_lock = threading.Lock()
        self._cond = threading.Condition()
        self._replies: dict[int, Message] = {}
        self._records: list[dict] = []
        self._pulses: list[PulseRecord] = []
        self._faults: list[dict] = []
        self._epoch = 0
        self._box_seq: int | None = None
        self._last_n: int | None = None
        self._report_every = 1
        self._closing = threading.Event()
        self._dead: SyncBoxError | None = None
        self._connected = threading.Event()
        self._internal: set[int] = set()
        self._thread: threading.Thread | None = None
        self._gc_held = False
        self.info: BoxInfo | None = None

    # -- connection ---------------------------------------------------------------------------------
    def _open_port(self):
        ser = self._factory(self.port, self.baudrate, 0.05)
        _guard_modem_line(ser, "dtr", True)
        _guard_modem_line(ser, "rts", False)
        return ser

    def open(self) -> BoxInfo:
        try:
            self._ser = self._open_port()
        except Exception as exc:  # serial.SerialException, OSError, ValueError for a bad URL
            self.log.write({"dir": "host", "event": "open_failed", "detail": str(exc)})
            self.log.close()
            raise SyncBoxError(f"cannot open sync box port: {exc}", path=self.port,
                               hint="check the cable and the port name (e.g. /dev/ttyACM0)") from None
        self.log.write({"dir": "host", "event": "open", "detail": self.port})
        # The reader thread stamps each line with the host clock: no full GC walk may stall it while open.
        hold_gc()
        self._gc_held = True
        self._connected.set()
        self._thread = threading.Thread(target=self._reader, name="syncbox-reader", daemon=True)
        self._thread.start()
        try:
            self.info = self.hello()
        except SyncBoxError:
            self.close()
            raise
        return self.info

    def close(self) -> None:
        try:
            self._closing.set()
            if self._thread is not None:
                self._thread.join(timeout=5)
            ser, self._ser = self._ser, None
            if ser is not None:
                try:
                    ser.close()
                except Exception:  # closing a port that already failed
                    pass
            self.log.write({"dir": "host", "event": "close", "detail": ""})
            self.log.close()
        finally:
            if self._gc_held:
                self._gc_held = False
                release_gc()

    def __enter__(self) -> "SyncBox":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- records --------------------------------------------------------------------------------------
    def _record(self, rec: dict, t: float) -> None:
        rec = {"t": t, **rec}
        self.log.write(rec, t=t)
        with self._cond:
            self._records.append(rec)

    def _fault(self, event: str, detail: str, t: float | None = None) -> None:
        t = self._clock() if t is None else t
        log.warning("sync box %s: %s: %s", self.port, event, detail)
        self._record({"dir": "host", "event": event, "detail": detail}, t)
        with self._cond:
            self._faults.append({"t": t, "event": event, "detail": detail})

    @property
    def faults(self) -> list[dict]:
        with self._cond:
            return list(self._faults)

    @property
    def pulses(self) -> list[PulseRecord]:
        with self._cond:
            return list(self._pulses)

    @property
    def latest_pulse(self) -> PulseRecord | None:
        with self._cond:
            return self._pulses[-1] if self._pulses else None

    def sync_log(self) -> SyncLog:
        with self._cond:
            recs = list(self._records)
        return sync_log_from_records(recs, source=str(self.log_path))

    def clock_fit(self) -> ClockFit:
        return self.sync_log().clock_fit()

    # -- the reader thread ------------------------------------------------------------------------------
    def _reader(self) -> None:
        buf = b""
        while not self._closing.is_set():
            ser = self._ser
            if ser is None:
                if not self._reconnect():
                    return
                buf = b""
                continue
            try:
                data = ser.read(max(1, getattr(ser, "in_waiting", 0) or 0))
            except Exception as exc:  # SerialException/OSError: the link is gone
                if self._closing.is_set():
                    return
                self._connected.clear()
                self._fault("disconnect", f"read failed: {exc}")
                self.log.sync()
                try:
                    ser.close()
                except Exception:
                    pass
                self._ser = None
                continue
            if not data:
                continue
            t = self._clock()
            buf += data
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                self._on_line(line.rstrip(b"\r"), t)
            if len(buf) > 4096:  # garbage without newlines: drop it rather than grow forever
                self._fault("bad_line", f"{len(buf)} bytes without a line end discarded", t)
                buf = b""

    def _reconnect(self) -> bool:
        for attempt, delay in enumerate(self.reconnect.delays(), start=1):
            if self._closing.wait(delay):
                return False
            try:
                ser = self._open_port()
            except Exception as exc:
                log.info("reconnect %d to %s failed: %s", attempt, self.port, exc)
                continue
            self._ser = ser
            self._connected.set()
            self._fault("reconnect", f"attempt {attempt}")
            for verb, fields in (("HELLO", {"proto": PROTOCOL_VERSION, "host": f"sportscap-{__version__}"}),
                                 ("STATUS", {})):
                try:
                    self._internal.add(self._send(verb, fields))
                except SyncBoxError:
                    break
            return True
        err = BoxDisconnectedError(f"sync box did not come back after {self.reconnect.attempts} reconnect attempts",
                                   path=self.port, hint=f"the log up to the disconnect is in {self.log_path}")
        self._fault("reconnect_failed", str(err))
        with self._cond:
            self._dead = err
            self._cond.notify_all()
        return False

    def _on_line(self, raw: bytes, t: float) -> None:
        text = raw.decode("ascii", "backslashreplace")
        try:
            msg = parse_line(raw)
        except ProtocolError as exc:
            self._record({"dir": "rx", "line": text, "bad": exc.message}, t)
            with self._cond:
                self._faults.append({"t": t, "event": "bad_line", "detail": exc.message})
            return
        if msg.verb == "BOOT":
            if self._box_seq is not None:
                self._fault("box_reboot", f"box restarted (fw {msg.get('fw')}): clock and counters reset", t)
            self._epoch += 1
            self._last_n = None
        elif self._box_seq is not None and seq_gap(self._box_seq, msg.seq):
            self._fault("seq_gap", f"{seq_gap(self._box_seq, msg.seq)} line(s) lost before seq {msg.seq}", t)
        self._box_seq = msg.seq
        self._record({"dir": "rx", "line": text, "seq": msg.seq, "verb": msg.verb, "f": dict(msg.fields),
                      "epoch": self._epoch}, t)
        if msg.verb == "PULSE":
            n = msg.get_int("n")
            if self._last_n is not None and n - self._last_n > self._report_every:
                self._fault("pulse_gap", f"pulses {self._last_n + 1}..{n - 1} not reported", t)
            self._last_n = n
            with self._cond:
                self._pulses.append(PulseRecord(n, msg.get_int("t") * 1e-6, t, self._epoch))
        elif msg.verb == "ERROR":
            self._fault("box_error", f"box reports {msg.get('code')}", t)
        elif msg.verb in ("ACK", "NAK"):
            re = msg.get_int("re")
            if msg.verb == "ACK" and msg.get("cmd") == "STATUS" and msg.get("state") == "RUNNING":
                n = msg.get_int("n")
                if self._last_n is not None and n > self._last_n:
                    self._fault("pulse_gap", f"pulses {self._last_n + 1}..{n} not received (box status n={n})", t)
                    self._last_n = n
            if re in self._internal:
                self._internal.discard(re)
                if msg.verb == "NAK" or (msg.get("cmd") == "HELLO" and msg.get("proto") != str(PROTOCOL_VERSION)):
                    self._fault("box_error", f"after reconnect the box answered {msg.verb} to {msg.get('cmd')}", t)
                return
            with self._cond:
                self._replies[re] = msg
                self._cond.notify_all()

    # -- commands -------------------------------------------------------------------------------------
    def _send(self, verb: str, fields: dict) -> int:
        with self._write_lock:
            seq = self._seq
            self._seq = (self._seq + 1) % 65536
            line = format_line(make_message(seq, verb, **fields))
            ser = self._ser
            if ser is None:
                raise SyncBoxError(f"cannot send {verb}: the sync box is disconnected", path=self.port)
            t = self._clock()
            try:
                ser.write(line)
                ser.flush()
            except Exception as exc:
                raise SyncBoxError(f"cannot send {verb}: {exc}", path=self.port) from None
            self._record({"dir": "tx", "line": line.decode("ascii").rstrip()}, t)
        return seq

    def command(self, verb: str, *, timeout_s: float | None = None, **fields: object) -> Message:
        """Send `verb` and wait for its ACK. Raises `SyncBoxError` on NAK, timeout or a dead link."""
        timeout = self.timeout_s if timeout_s is None else timeout_s
        deadline = self._clock() + timeout
        if self._dead is not None:
            raise self._dead
        if not self._connected.wait(timeout):
            raise SyncBoxError(f"{verb}: the sync box is disconnected (waited {timeout:.1f} s)", path=self.port)
        seq = self._send(verb, fields)
        with self._cond:
            while seq not in self._replies:
                if self._dead is not None:
                    raise self._dead
                left = deadline - self._clock()
                if left <= 0:
                    raise SyncBoxError(f"no reply to {verb} within {timeout:.1f} s", path=self.port,
                                       hint="is the box powered and on this port?")
                self._cond.wait(min(left, 0.05))
            reply = self._replies.pop(seq)
        if reply.verb == "NAK":
            raise SyncBoxError(f"box refused {verb}: {reply.get('code')} (state {reply.get('state', '?')})",
                               path=self.port)
        return reply

    def hello(self) -> BoxInfo:
        reply = self.command("HELLO", proto=PROTOCOL_VERSION, host=f"sportscap-{__version__}")
        proto = int(reply.get("proto", "0"))
        if proto != PROTOCOL_VERSION:
            raise SyncBoxError(f"box speaks protocol v{proto}, this host v{PROTOCOL_VERSION}", path=self.port,
                               hint="update the box firmware or sportscap")
        rate = reply.get("rate")
        return BoxInfo(reply.get("id", "?"), reply.get("fw", "?"), proto, float(rate) if rate else None,
                       reply.get("state"))

    def ping(self) -> PingSample:
        t0 = self._clock()
        reply = self.command("PING")
        return PingSample(t0, self._clock(), reply.get_int("t") * 1e-6)

    def arm(self, rate_hz: float | None = None, report_every: int | None = None) -> Message:
        fields: dict[str, object] = {}
        if rate_hz is not None:
            fields["rate"] = float(rate_hz)
        if report_every is not None:
            fields["report"] = int(report_every)
        reply = self.command("ARM", **fields)
        self._report_every = int(reply.get("report", "1"))
        return reply

    def start(self) -> Message:
        with self._cond:
            self._last_n = 0
        return self.command("START")

    def stop(self) -> Message:
        reply = self.command("STOP")
        got = len([p for p in self.pulses if p.epoch == self._epoch])
        total = int(reply.get("n", "0"))
        if total and got * self._report_every < total - self._report_every:
            self._fault("pulse_gap", f"box fired {total} pulses, {got} reported lines received")
        return reply

    def status(self) -> Message:
        return self.command("STATUS")

    def modem_status(self) -> dict[str, bool | None]:
        """CTS/DSR/RI/CD of the port; None for lines the port cannot report (a pty raises ENOTTY)."""
        ser = self._ser
        out: dict[str, bool | None] = {}
        for name in ("cts", "dsr", "ri", "cd"):
            try:
                out[name] = bool(getattr(ser, name)) if ser is not None else None
            except (OSError, ValueError, AttributeError) as exc:
                log.debug("cannot read %s on %s: %s", name, self.port, exc)
                out[name] = None
            except Exception as exc:  # serial.SerialException on some adapters
                log.debug("cannot read %s on %s: %s", name, self.port, exc)
                out[name] = None
        return out

    def wait_until(self, predicate: Callable[["SyncBox"], bool], timeout_s: float) -> bool:
        """Block until `predicate(self)` holds (checked every 10 ms) or the time is up."""
        end = self._clock() + timeout_s
        while self._clock() < end:
            if predicate(self):
                return True
            if self._dead is not None:
                raise self._dead
            time.sleep(0.01)
        return predicate(self)


__all__ = ["BoxInfo", "PingSample", "PulseRecord", "ReconnectPolicy", "SyncBox"]
