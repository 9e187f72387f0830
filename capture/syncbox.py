"""Driver for the sync/trigger box (protocol v1, docs/sync-box-protocol.md) over pyserial.

A background reader thread owns the port: it timestamps every received line with the host monotonic
clock, logs it (`capture.synclog.EventLog`, flushed per line), dispatches replies to waiting commands and
keeps the pulse record. When the link fails (a read raises: cable pulled, box reset, pty closed) it logs a
`disconnect`, reopens the same port name with exponential backoff (`ReconnectPolicy`), re-handshakes
(HELLO) and asks STATUS; lines lost meanwhile show up as `seq_gap`/`pulse_gap` faults. Nothing already
logged is touched. Commands block until their ACK (or raise `SyncBoxError` on NAK/timeout).

A line that fails its checksum or the grammar, or a reply that lacks a field the host needs, is logged and
skipped (`bad_line`); the reader thread never ends on one, and if it ends for any other reason the next
command says so. A command whose reply came back corrupt (or was lost: a gap in the box's sequence numbers
while it waited) is sent again under a new sequence number, up to `retries` times; the new number keeps a
late reply to the old one from being taken for the new. START and STOP are not repeatable, so a retry's
`NAK BAD_STATE` naming the state the first one would have reached means the first one was carried out.
A session that ARMed or STARTed the box and ends without STOP (an error, Ctrl-C) STOPs and DISARMs it in
`close()`, so a failed recording never leaves the box RUNNING.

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
from capture.errors import BoxDisconnectedError, BoxRefusedError, ProtocolError, SyncBoxError
from capture.protocol import (PROTOCOL_VERSION, Message, format_line, make_message, parse_line, reply_seq_hint,
                              seq_gap, validate_reply)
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


@dataclass
class _Wait:
    """One sent command waiting for its reply (keyed by the host seq it went out under)."""

    verb: str
    sent_s: float
    reply: Message | None = None
    corrupt: str | None = None   # its reply arrived damaged (the reason)
    suspect: str | None = None   # a line that may have been its reply was damaged or lost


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
                 serial_factory: Callable = _default_factory, retries: int = 3):
        self.port = port
        self.baudrate = baudrate
        self.timeout_s = timeout_s
        self.retries = retries   # extra tries of a command whose reply was corrupt or lost
        self.reconnect = reconnect
        self._clock = clock
        self._factory = serial_factory
        self.log = EventLog(log_path)
        self.log_path = Path(log_path)
        self._ser = None
        self._seq = 0
        self._write_lock = threading.Lock()
        self._cond = threading.Condition()
        self._waits: dict[int, _Wait] = {}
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
        self._armed = False      # this session may have left the box ARMED ...
        self._running = False    # ... or RUNNING: close() STOPs / DISARMs it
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
        try:
            # The reader thread stamps each line with the host clock: no full GC walk may stall it while open.
            hold_gc()
            self._gc_held = True
            self._connected.set()
            self._thread = threading.Thread(target=self._reader, name="syncbox-reader", daemon=True)
            self._thread.start()
            self.info = self.hello()
        except BaseException:  # a refused HELLO, or Ctrl-C during the collection: leave nothing open
            self.close()
            raise
        return self.info

    def close(self) -> None:
        try:
            if self._armed or self._running:
                self._leave_idle()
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
        try:
            self._read_loop()
        except BaseException as exc:  # a bug or a failing log disk: say so to every command, never die silently
            err = SyncBoxError(f"the sync box reader thread stopped: {type(exc).__name__}: {exc}", path=self.port,
                               hint=f"the log up to here is in {self.log_path}")
            with self._cond:
                self._dead = err
                self._cond.notify_all()
            log.error("%s", err)
            try:
                self._record({"dir": "host", "event": "reader_died", "detail": str(err)}, self._clock())
            except Exception:  # the log itself may be what failed
                pass

    def _read_loop(self) -> None:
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
                self._handle_line(line.rstrip(b"\r"), t)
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
                    self._send(verb, fields, internal=True)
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

    def _handle_line(self, raw: bytes, t: float) -> None:
        try:
            self._on_line(raw, t)
        except Exception as exc:  # whatever one line does, it is that line's fault, not the session's
            self._bad_line(raw.decode("ascii", "backslashreplace"), f"line not handled: {type(exc).__name__}: {exc}",
                           t, hint=None)

    def _bad_line(self, text: str, reason: str, t: float, hint: int | None) -> None:
        """Log a line we cannot use and skip it; tell a command waiting for it (by `hint`, its re=) or all."""
        self._record({"dir": "rx", "line": text, "bad": reason}, t)
        with self._cond:
            self._faults.append({"t": t, "event": "bad_line", "detail": reason})
            if hint is not None:
                if hint in self._waits:
                    self._waits[hint].corrupt = reason
            else:
                for w in self._waits.values():
                    w.suspect = w.suspect or reason
            self._cond.notify_all()

    def _on_line(self, raw: bytes, t: float) -> None:
        text = raw.decode("ascii", "backslashreplace")
        try:
            msg = parse_line(raw)
        except ProtocolError as exc:
            self._bad_line(text, exc.message, t, reply_seq_hint(raw))
            return
        if msg.verb == "BOOT":
            if self._box_seq is not None:
                self._fault("box_reboot", f"box restarted (fw {msg.get('fw')}): clock and counters reset", t)
            self._epoch += 1
            self._last_n = None
        elif self._box_seq is not None and seq_gap(self._box_seq, msg.seq):
            lost = f"{seq_gap(self._box_seq, msg.seq)} line(s) lost before seq {msg.seq}"
            self._fault("seq_gap", lost, t)
            with self._cond:
                for w in self._waits.values():
                    w.suspect = w.suspect or lost
        self._box_seq = msg.seq   # a well-formed line counts in the sequence even if its content is refused below
        try:
            validate_reply(msg, text)
        except ProtocolError as exc:
            self._bad_line(text, exc.message, t, msg.get_int("re"))
            return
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
            re, cmd = msg.get_int("re"), msg.get("cmd")
            if msg.verb == "ACK" and cmd == "STATUS" and msg.get("state") == "RUNNING":
                n = msg.get_int("n")
                if self._last_n is not None and n > self._last_n:
                    self._fault("pulse_gap", f"pulses {self._last_n + 1}..{n} not received (box status n={n})", t)
                    self._last_n = n
            with self._cond:
                internal = re in self._internal
                self._internal.discard(re)
                w = self._waits.get(re)
                if w is not None:
                    if cmd == w.verb:
                        w.reply = msg
                    else:
                        w.corrupt = f"reply to seq {re} is for {cmd}, it was {w.verb}"
                    self._cond.notify_all()
            if internal and (msg.verb == "NAK" or (cmd == "HELLO" and msg.get("proto") != str(PROTOCOL_VERSION))):
                self._fault("box_error", f"after reconnect the box answered {msg.verb} to {cmd}", t)

    # -- commands -------------------------------------------------------------------------------------
    def _send(self, verb: str, fields: dict, *, wait: bool = False, internal: bool = False) -> int:
        with self._write_lock:
            seq = self._seq
            self._seq = (self._seq + 1) % 65536
            line = format_line(make_message(seq, verb, **fields))
            ser = self._ser
            if ser is None:
                raise SyncBoxError(f"cannot send {verb}: the sync box is disconnected", path=self.port)
            t = self._clock()
            with self._cond:  # registered before the write: the reply may be back before write() returns
                if wait:
                    self._waits[seq] = _Wait(verb, t)
                if internal:
                    self._internal.add(seq)
            try:
                ser.write(line)
                ser.flush()
            except Exception as exc:
                with self._cond:
                    self._waits.pop(seq, None)
                raise SyncBoxError(f"cannot send {verb}: {exc}", path=self.port) from None
            self._record({"dir": "tx", "line": line.decode("ascii").rstrip()}, t)
        return seq

    def command(self, verb: str, *, timeout_s: float | None = None, retries: int | None = None,
                done_state: str | None = None, **fields: object) -> Message:
        """Send `verb` and wait for its ACK. Raises `BoxRefusedError` on NAK, `SyncBoxError` on a timeout,
        corrupt replies or a dead link.

        A reply that comes back corrupt, or may have been lost (the box's seq jumped while waiting), is asked
        for again (`retries`, default `self.retries`) under a new seq; a good reply to any of the tries is
        taken. `done_state`: for a command that cannot be repeated (START, STOP), the state it leads to: a
        retry's `NAK BAD_STATE` in that state means the first try was carried out, and that NAK is returned.
        """
        return self._command(verb, timeout_s, retries, done_state, fields)[0]

    def _command(self, verb: str, timeout_s: float | None, retries: int | None, done_state: str | None,
                 fields: dict) -> tuple[Message, float]:
        timeout = self.timeout_s if timeout_s is None else timeout_s
        tries = 1 + max(0, self.retries if retries is None else retries)
        seqs: list[int] = []
        failed: list[tuple[str, str]] = []   # (corrupt_reply | lost_reply, why) of each failed try
        try:
            for attempt in range(1, tries + 1):
                if self._dead is not None:
                    raise self._dead
                if not self._connected.wait(timeout):
                    if self._dead is not None:
                        raise self._dead
                    raise SyncBoxError(f"{verb}: the sync box is disconnected (waited {timeout:.1f} s)",
                                       path=self.port)
                seq = self._send(verb, fields, wait=True)
                seqs.append(seq)
                deadline = self._clock() + timeout
                with self._cond:
                    while True:
                        got = next((s for s in seqs if self._waits[s].reply is not None), None)
                        if got is not None:
                            break
                        w = self._waits[seq]
                        if w.corrupt is not None:
                            event, why = "corrupt_reply", w.corrupt
                            break
                        if self._dead is not None:
                            raise self._dead
                        left = deadline - self._clock()
                        if left <= 0:
                            event, why = "lost_reply", w.suspect
                            break
                        self._cond.wait(min(left, 0.05))
                    if got is not None:
                        reply, sent_s = self._waits[got].reply, self._waits[got].sent_s
                        break
                if why is None:  # silence, with nothing damaged or lost meanwhile: no box there to ask again
                    before = (f" (after {len(failed)} tries with a corrupt or lost reply: {failed[-1][1]})"
                              if failed else "")
                    raise SyncBoxError(f"no reply to {verb} within {timeout:.1f} s{before}", path=self.port,
                                       hint="is the box powered and on this port?")
                failed.append((event, why))
                more = "asking again" if attempt < tries else "giving up"
                self._fault(event, f"{verb} (seq {seq}, try {attempt} of {tries}): {why}; {more}")
            else:
                damaged = [why for event, why in failed if event == "corrupt_reply"]
                what = (f"corrupt reply to {verb} ({tries} tries): {damaged[-1]}" if damaged else
                        f"reply to {verb} lost ({tries} tries; the box's lines were damaged or lost): {failed[-1][1]}")
                raise SyncBoxError(what, path=self.port,
                                   hint=f"the link damages lines: check the cable and the baud rate; every line "
                                        f"received is in {self.log_path}")
        finally:
            with self._cond:
                for s in seqs:
                    self._waits.pop(s, None)
        if reply.verb == "NAK":
            if (done_state is not None and got != seqs[0] and reply.get("code") == "BAD_STATE"
                    and reply.get("state") == done_state):
                self._record({"dir": "host", "event": "retry_done",
                              "detail": f"{verb}: the box is {done_state}, so the try whose reply was lost was "
                                        f"carried out"}, self._clock())
                return reply, sent_s
            raise BoxRefusedError(f"box refused {verb}: {reply.get('code')} (state {reply.get('state', '?')})",
                                  path=self.port)
        return reply, sent_s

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
        reply, t0 = self._command("PING", None, None, None, {})  # t0: when the answered try went out
        return PingSample(t0, self._clock(), reply.get_int("t") * 1e-6)

    def arm(self, rate_hz: float | None = None, report_every: int | None = None) -> Message:
        fields: dict[str, object] = {}
        if rate_hz is not None:
            fields["rate"] = float(rate_hz)
        if report_every is not None:
            fields["report"] = int(report_every)
        was, self._armed = self._armed, True   # before the send: a lost reply may still have ARMed it
        try:
            reply = self.command("ARM", **fields)
        except BoxRefusedError:
            self._armed = was
            raise
        self._report_every = int(reply.get("report", "1"))
        return reply

    def start(self) -> Message:
        """START; returns its ACK (or, when the ACK was lost and a retry found the box RUNNING, that NAK)."""
        with self._cond:
            self._last_n = 0
        was, self._running = self._running, True
        try:
            return self.command("START", done_state="RUNNING")
        except BoxRefusedError:
            self._running = was
            raise

    def stop(self) -> Message:
        """STOP; returns its ACK (state, n, t), or when that was lost the STATUS reply, which says the same."""
        reply = self.command("STOP", done_state="IDLE")
        self._running = self._armed = False
        if reply.verb == "NAK":
            reply = self.status()
        got = len([p for p in self.pulses if p.epoch == self._epoch])
        total = reply.get_int("n")
        if total and got * self._report_every < total - self._report_every:
            self._fault("pulse_gap", f"box fired {total} pulses, {got} reported lines received")
        return reply

    def status(self) -> Message:
        return self.command("STATUS")

    def disarm(self) -> Message:
        """ARMED -> IDLE (DISARM; in IDLE a no-op)."""
        reply = self.command("DISARM")
        self._armed = False
        return reply

    def _leave_idle(self) -> None:
        """On the way out of a session that ARMed/STARTed the box and did not STOP it: STOP and DISARM, best
        effort (each failure is a warning: the session is ending with another error already)."""
        self._record({"dir": "host", "event": "leave_idle",
                      "detail": f"closing with the box {'RUNNING' if self._running else 'ARMED'}: STOP, DISARM"},
                     self._clock())
        steps = (("STOP", lambda: self.command("STOP", done_state="IDLE")),) if self._running else ()
        for verb, step in (*steps, ("DISARM", self.disarm)):
            try:
                step()
            except SyncBoxError as exc:
                log.warning("could not %s the sync box on the way out: %s", verb, exc)
        self._running = self._armed = False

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
