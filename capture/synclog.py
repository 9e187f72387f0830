"""The sync log: an append-only JSON-lines record of every line to and from the box, with host time.

One JSON object per line, written and flushed as it happens (fsync at most every `fsync_every_s` and on
close), so a crash or a pulled cable loses nothing already received. It is a log, not a document: it is
appended in place rather than written atomically, and a reader tolerates one torn last line.

Records (`t` = host monotonic seconds, `wall` = host Unix time; every record has both):

    {"t", "wall", "dir": "tx", "line": "$3,PING*1C"}
    {"t", "wall", "dir": "rx", "line": "...", "seq", "verb", "f": {fields}, "epoch"}
    {"t", "wall", "dir": "rx", "line": "...", "bad": "<why it was rejected>"}
    {"t", "wall", "dir": "host", "event": "open|disconnect|reconnect|reconnect_failed|seq_gap|pulse_gap|box_error|box_reboot|close", "detail"}
    (also corrupt_reply|lost_reply|retry_done|leave_idle|reader_died: docs/sync-box-protocol.md, host behaviour)

`epoch` counts BOOT messages: a box reset restarts its clock and counters, so clock fits are per epoch.
"""
from __future__ import annotations

import json
import logging
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capture.clock import ClockFit, fit_clock
from capture.errors import AlignmentError
from capture.errors import SyncLogVersionError
from core.errors import MissingFileError
from core.errors import newer_version_error

log = logging.getLogger(__name__)

LOG_FORMAT = "sportscap.synclog"
LOG_VERSION = 1


class EventLog:
    """Append-only JSON-lines writer, thread-safe; every record is flushed when written. A new file starts
    with a header record naming its `log_format` and version."""

    def __init__(self, path: str | Path, *, fsync_every_s: float = 0.5, log_format: str = LOG_FORMAT,
                 log_version: int = LOG_VERSION):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fresh = not self.path.exists() or self.path.stat().st_size == 0
        self._fh = open(self.path, "a", encoding="utf-8")
        self._lock = threading.Lock()
        self._fsync_every_s = fsync_every_s
        self._last_sync = 0.0
        if fresh:
            self.write({"dir": "host", "event": "header", "format": log_format, "version": log_version})

    def write(self, record: dict, *, t: float | None = None) -> None:
        rec = {"t": time.monotonic() if t is None else t, "wall": time.time(), **record}
        text = json.dumps(rec, separators=(",", ":")) + "\n"
        with self._lock:
            if self._fh.closed:
                return
            self._fh.write(text)
            self._fh.flush()
            now = time.monotonic()
            if now - self._last_sync >= self._fsync_every_s:
                os.fsync(self._fh.fileno())
                self._last_sync = now

    def sync(self) -> None:
        with self._lock:
            if not self._fh.closed:
                self._fh.flush()
                os.fsync(self._fh.fileno())

    def close(self) -> None:
        with self._lock:
            if not self._fh.closed:
                self._fh.flush()
                os.fsync(self._fh.fileno())
                self._fh.close()


def read_records(path: str | Path) -> list[dict]:
    """All records of a sync log. A torn (unparseable) LAST line is skipped with a warning; one in the
    middle is an `AlignmentError` (the file was edited or damaged)."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError("sync log not found", path=path)
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    out = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            if i == len(lines) - 1:
                log.warning("%s: ignoring a torn last line (the writer was interrupted)", path)
                continue
            raise AlignmentError(f"line {i + 1} is not JSON", path=path) from None
        if not isinstance(rec, dict) or not isinstance(rec.get("t"), (int, float)):
            raise AlignmentError(f"line {i + 1} is not a sync-log record (needs a numeric 't')", path=path)
        out.append(rec)
    if out and out[0].get("format") == LOG_FORMAT and int(out[0].get("version", 0)) > LOG_VERSION:
        raise newer_version_error("sync log format", out[0]["version"], str(LOG_VERSION), path=path,
                                  cls=SyncLogVersionError)
    return out


@dataclass(frozen=True)
class SyncLog:
    """What a sync log says, as arrays. Pulses and pings are of all epochs; select with `epoch`.

    pulse_n:        (P,) int64, pulse count since START (1 = first pulse)
    pulse_device_s: (P,) float64, device time of the pulse, seconds
    pulse_host_s:   (P,) float64, host monotonic time the PULSE line arrived, seconds
    pulse_epoch:    (P,) int64
    ping_host_s:    (Q,) float64, midpoint of send and receive, host seconds
    ping_rtt_s:     (Q,) float64, round trip, seconds
    ping_device_s:  (Q,) float64, device time in the reply
    ping_epoch:     (Q,) int64
    start_device_s: device time of each START acknowledged (the pulse train's origin), per start
    """

    pulse_n: np.ndarray
    pulse_device_s: np.ndarray
    pulse_host_s: np.ndarray
    pulse_epoch: np.ndarray
    ping_host_s: np.ndarray
    ping_rtt_s: np.ndarray
    ping_device_s: np.ndarray
    ping_epoch: np.ndarray
    start_device_s: tuple[float, ...]
    start_epoch: tuple[int, ...]
    rate_hz: float | None
    faults: tuple[dict, ...]
    box_id: str | None
    firmware: str | None
    source: str = ""

    def fault_counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for f in self.faults:
            counts[f["event"]] = counts.get(f["event"], 0) + 1
        return counts

    def last_epoch(self) -> int:
        eps = np.concatenate([self.pulse_epoch, self.ping_epoch])
        return int(eps.max()) if eps.size else 0

    def clock_fit(self, epoch: int | None = None) -> ClockFit:
        """Robust device-vs-host fit over the pings and pulses of one epoch (default: the last)."""
        e = self.last_epoch() if epoch is None else epoch
        pm, qm = self.pulse_epoch == e, self.ping_epoch == e
        host = np.concatenate([self.pulse_host_s[pm], self.ping_host_s[qm]])
        dev = np.concatenate([self.pulse_device_s[pm], self.ping_device_s[qm]])
        kind = np.array(["pulse"] * int(pm.sum()) + ["ping"] * int(qm.sum()))
        rtt = np.concatenate([np.full(int(pm.sum()), np.nan), self.ping_rtt_s[qm]])
        try:
            return fit_clock(host, dev, kind, rtt_s=rtt)
        except AlignmentError as exc:
            raise AlignmentError(exc.message, path=self.source or None) from None


def sync_log_from_records(records: list[dict], source: str = "") -> SyncLog:
    """Turn log records (as read, or as the driver keeps them in memory) into a `SyncLog`."""
    pulses, pings, starts, faults = [], [], [], []
    sent: dict[int, float] = {}
    rate = box_id = fw = None
    for rec in records:
        d = rec.get("dir")
        if d == "tx":
            line = rec.get("line", "")
            if ",PING" in line:
                try:
                    sent[int(line[1:line.index(",")])] = float(rec["t"])
                except ValueError:
                    pass
        elif d == "rx" and "verb" in rec:
            f, verb, ep = rec.get("f", {}), rec["verb"], int(rec.get("epoch", 0))
            if verb == "PULSE":
                pulses.append((int(f["n"]), int(f["t"]) * 1e-6, float(rec["t"]), ep))
            elif verb == "ACK":
                cmd = f.get("cmd")
                if cmd == "PING" and int(f["re"]) in sent:
                    t_send = sent.pop(int(f["re"]))
                    pings.append((0.5 * (t_send + rec["t"]), rec["t"] - t_send, int(f["t"]) * 1e-6, ep))
                elif cmd == "START":
                    starts.append((int(f["t"]) * 1e-6, ep))
                if "rate" in f:
                    rate = float(f["rate"])
                if cmd == "HELLO":
                    box_id, fw = f.get("id"), f.get("fw")
        elif d == "host" and rec.get("event") not in (None, "header", "open", "close"):
            faults.append(rec)
    P = np.array(pulses, dtype=np.float64).reshape(-1, 4)
    Q = np.array(pings, dtype=np.float64).reshape(-1, 4)
    return SyncLog(
        pulse_n=P[:, 0].astype(np.int64), pulse_device_s=P[:, 1], pulse_host_s=P[:, 2],
        pulse_epoch=P[:, 3].astype(np.int64),
        ping_host_s=Q[:, 0], ping_rtt_s=Q[:, 1], ping_device_s=Q[:, 2], ping_epoch=Q[:, 3].astype(np.int64),
        start_device_s=tuple(s for s, _ in starts), start_epoch=tuple(e for _, e in starts),
        rate_hz=rate, faults=tuple(faults), box_id=box_id, firmware=fw, source=source,
    )


def load_sync_log(path: str | Path) -> SyncLog:
    """Read a sync log file into a `SyncLog`."""
    return sync_log_from_records(read_records(path), source=str(path))


__all__ = ["EventLog", "LOG_FORMAT", "LOG_VERSION", "SyncLog", "load_sync_log", "read_records",
           "sync_log_from_records"]
