"""The driver against the simulated box on a real pty: handshake, commands, drift, faults, the log."""
from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from capture.boxsim import BoxCore, FaultPlan, PtyBox
from capture.errors import BoxDisconnectedError, BoxRefusedError, SyncBoxError
from capture.protocol import format_line, make_message, parse_line
from capture.synclog import load_sync_log, read_records
from capture.syncbox import ReconnectPolicy, SyncBox


def _capture(box: SyncBox, seconds: float, ping_every: float = 0.1) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        time.sleep(ping_every)
        try:
            box.ping()
        except SyncBoxError:  # during an outage: the capture goes on
            pass


def test_drift_disconnect_and_log_survive_a_pulled_cable(tmp_path):
    """100 ppm drift, cable pulled mid-capture: detected, reconnected, reported; nothing logged is lost."""
    log_path = tmp_path / "sync.jsonl"
    faults = FaultPlan(disconnect_at_pulse=240, disconnect_for_s=0.4)
    with PtyBox(rate_hz=120, drift_ppm=100.0, offset_s=1234.5, faults=faults) as sim:
        with SyncBox(sim.port, log_path=log_path, reconnect=ReconnectPolicy(attempts=10, initial_delay_s=0.05)) as box:
            assert box.info.box_id == "SIM0001" and box.info.protocol == 1
            box.arm(rate_hz=120)
            box.start()
            assert box.wait_until(lambda b: b.latest_pulse is not None and b.latest_pulse.n >= 230, 60)
            before = log_path.read_bytes()       # everything logged before the cable is pulled
            _capture(box, 10.0)
            stop = box.stop()
            fit = box.clock_fit()
            events = [f["event"] for f in box.faults]
        truth_offset = sim.device_time(fit.host_ref_s) - fit.device_ref_s
    assert "disconnect" in events and "reconnect" in events
    assert "pulse_gap" in events or "seq_gap" in events
    assert len(sim.disconnects) == 1
    # The log is append-only: the bytes before the outage are still its prefix, and every line is JSON.
    after = log_path.read_bytes()
    assert after.startswith(before)
    recs = read_records(log_path)
    assert [r["event"] for r in recs if r.get("event") in ("disconnect", "reconnect")] == ["disconnect", "reconnect"]
    sync = load_sync_log(log_path)
    n = sync.pulse_n
    down = next(r["t"] for r in recs if r.get("event") == "disconnect")
    early = n[sync.pulse_host_s < down]
    assert np.array_equal(early, np.arange(1, early.size + 1))   # every pulse before the outage, in order
    assert n.max() == int(stop.get("n")) or n.max() >= int(stop.get("n")) - 1
    # Drift: 100 ppm. The floor of the pty latency wanders by ~30-40 us on a loaded 2-core host: over a
    # 5 s capture that was up to 16 ppm, so the capture runs 10 s; bench/capture_drift.py measures longer
    # runs (the estimator itself is checked to < 1 ppm in test_clock.py). On a host kept busy (two CPU-bound
    # processes beside the suite) whole stretches of pulses arrive ms late: the fit says so by the scatter of
    # its envelope: the error stayed within 3 x scatter / span in all 16 runs measured (2 s and 12 s captures,
    # with and without the two processes; errors 0.9-673 ppm), so the limit is 15 ppm or 4 x that.
    limit = max(15.0, 4 * fit.residual_rms_us / fit.span_s)
    print(f"drift estimate {fit.drift_ppm:.2f} ppm (truth 100, limit {limit:.1f}), envelope scatter "
          f"{fit.residual_rms_us:.1f} us, offset error {truth_offset * 1e6:.0f} us")
    assert abs(fit.drift_ppm - 100.0) < limit
    assert abs(truth_offset) < 2e-3


def test_bad_checksums_and_dropped_lines_are_counted_not_fatal(tmp_path):
    with PtyBox(rate_hz=200, faults=FaultPlan(corrupt_every=7, drop_every=11)) as sim:
        with SyncBox(sim.port, log_path=tmp_path / "s.jsonl", timeout_s=10.0) as box:
            box.arm()
            box.start()
            assert box.wait_until(lambda b: b.latest_pulse is not None and b.latest_pulse.n > 150, 60)
            kinds = {f["event"] for f in box.faults}
    assert {"bad_line", "seq_gap", "pulse_gap"} <= kinds
    bad = [r for r in read_records(tmp_path / "s.jsonl") if "bad" in r]
    assert bad and all("checksum" in r["bad"] for r in bad)


def test_nak_and_timeouts_are_user_errors(tmp_path):
    with PtyBox() as sim:
        with SyncBox(sim.port, log_path=tmp_path / "s.jsonl", timeout_s=5.0) as box:
            with pytest.raises(SyncBoxError, match="refused START: BAD_STATE"):
                box.start()  # not ARMed
            st = box.status()
            assert st.get("state") == "IDLE"
            assert set(box.modem_status().values()) <= {None, True, False}  # a pty: ENOTTY, guarded
            sim.stop()       # the box goes away for good
            with pytest.raises(SyncBoxError):
                box.ping()


def test_box_that_never_comes_back(tmp_path):
    sim = PtyBox(faults=FaultPlan(disconnect_at_pulse=5, disconnect_for_s=30)).start()
    try:
        with SyncBox(sim.port, log_path=tmp_path / "s.jsonl", timeout_s=10.0,
                     reconnect=ReconnectPolicy(attempts=3, initial_delay_s=0.02, max_delay_s=0.05)) as box:
            box.arm()
            box.start()
            deadline = time.monotonic() + 60.0   # the reconnects give up after ~0.1 s; a busy host takes longer
            while not any(f["event"] == "reconnect_failed" for f in box.faults) and time.monotonic() < deadline:
                time.sleep(0.02)
            with pytest.raises(BoxDisconnectedError, match="did not come back"):
                box.ping()
    finally:
        sim.stop()
    assert any(r.get("event") == "reconnect_failed" for r in read_records(tmp_path / "s.jsonl"))


def test_open_bad_port_names_it(tmp_path):
    with pytest.raises(SyncBoxError, match="cannot open sync box port") as exc:
        SyncBox(str(tmp_path / "nope"), log_path=tmp_path / "s.jsonl").open()
    assert "nope" in str(exc.value)


def test_box_core_state_machine_and_pulse_timing():
    core = BoxCore(rate_hz=100, drift_ppm=1000.0, offset_s=5.0, t0=0.0)
    send = lambda seq, verb, **f: [parse_line(x) for x in core.handle(format_line(make_message(seq, verb, **f)), 0.0)]
    assert send(0, "HELLO", proto=2)[-1].get("code") == "BAD_VERSION"
    assert send(1, "ARM", rate=100.0)[-1].get("state") == "ARMED"
    assert send(2, "START")[-1].verb == "ACK"
    lines, fired = core.tick(1.0)
    # 1 s of host time is 1.001 s of box time: pulses at box times 0, 0.01, ..., 1.00 -> 101 pulses.
    assert fired == list(range(1, 102))
    ts = np.array([parse_line(x).get_int("t") for x in lines]) * 1e-6
    assert np.allclose(np.diff(ts), 0.01, atol=1.5e-6)


def test_log_torn_last_line_is_tolerated(tmp_path):
    p = tmp_path / "s.jsonl"
    p.write_text(json.dumps({"t": 1.0, "dir": "host", "event": "open"}) + "\n" + '{"t": 2.0, "dir": "rx", "li')
    assert len(read_records(p)) == 1


# -- a scripted box in this process: exact control over which reply is damaged --------------------------------
def _corrupt(line: bytes) -> bytes:
    """The same damage as FaultPlan.corrupt_every: the checksum flipped, the text intact."""
    star = line.rindex(b"*")
    return line[:star + 1] + f"{int(line[star + 1:star + 3], 16) ^ 0x5A:02X}".encode() + b"\r\n"


class ScriptedPort:
    """A serial port with a `BoxCore` behind it: answers at once, fires pulses as time passes, and lets a test
    rewrite replies (`tamper(msg, lines) -> lines`, msg the host command) or inject lines of its own."""

    def __init__(self, tamper=None, rate_hz: float = 120.0):
        self.core = BoxCore(rate_hz=rate_hz, t0=time.monotonic())
        self.tamper = tamper
        self.sent: list[str] = []        # host command verbs, in order
        self._buf = bytearray()
        self._cond = threading.Condition()
        self.port = "scripted"

    @property
    def in_waiting(self) -> int:
        return len(self._buf)

    def inject(self, line: bytes) -> None:
        with self._cond:
            self._buf += line
            self._cond.notify_all()

    def read(self, n: int) -> bytes:
        with self._cond:
            self._buf += b"".join(self.core.tick(time.monotonic())[0])
            if not self._buf:
                self._cond.wait(0.02)
            out = bytes(self._buf[:n])
            del self._buf[:n]
            return out

    def write(self, data: bytes) -> None:
        msg = parse_line(data)
        with self._cond:
            self.sent.append(msg.verb)
            lines = self.core.handle(data, time.monotonic())
            if self.tamper is not None:
                lines = self.tamper(msg, lines)
            self._buf += b"".join(lines)
            self._cond.notify_all()

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


def _scripted(tmp_path, port: ScriptedPort, **kw) -> SyncBox:
    return SyncBox("scripted", log_path=tmp_path / "s.jsonl", serial_factory=lambda *a: port, **kw)


def _nth(verb: str, which: set[int], damage=_corrupt):
    """tamper: damage the reply to the listed occurrences (1-based) of `verb`."""
    seen = {"n": 0}

    def tamper(msg, lines):
        if msg.verb != verb:
            return lines
        seen["n"] += 1
        return [damage(x) for x in lines] if seen["n"] in which else lines
    return tamper


def test_a_malformed_frame_is_skipped_and_the_reader_lives_on(tmp_path):
    """A good-checksum ACK to STATUS, RUNNING but without n= (issue 15.4): logged, skipped, nothing dies."""
    without_n = lambda line: format_line(make_message(parse_line(line).seq, "ACK", re=parse_line(line).get("re"),
                                                      cmd="STATUS", state="RUNNING"))
    port = ScriptedPort(tamper=_nth("STATUS", {1}, damage=without_n))
    with _scripted(tmp_path, port, timeout_s=10.0) as box:
        box.arm()
        box.start()
        port.inject(b"".join(port.core._emit("ACK", re=4242, cmd="STATUS", state="RUNNING")))  # unsolicited
        st = box.status()                   # the first reply lacks n: skipped, the command asked again
        assert st.get("state") == "RUNNING" and st.get_int("n") >= 0
        assert box.ping().device_s > 0      # the reader still runs
        assert box._thread.is_alive()
        bad = [f for f in box.faults if f["event"] == "bad_line"]
    assert len(bad) >= 2 and all("lacks" in f["detail"] and "'n'" in f["detail"] for f in bad[:2])
    logged = [r for r in read_records(tmp_path / "s.jsonl") if "bad" in r]
    assert len(logged) >= 2 and "verb" not in logged[0]   # a sync log reader skips them


def test_a_reader_that_dies_is_reported_by_the_next_command(tmp_path):
    port = ScriptedPort()
    with _scripted(tmp_path, port, timeout_s=30.0) as box:
        def broken(raw, t):
            raise RuntimeError("simulated bug in the reader")
        box._on_line = broken
        box._handle_line = broken
        t0 = time.monotonic()
        with pytest.raises(SyncBoxError, match="reader.*stopped.*simulated bug"):
            box.ping()
        assert time.monotonic() - t0 < 25.0   # said at once, not after the 30 s "no reply" wait
    assert any(r.get("event") == "reader_died" for r in read_records(tmp_path / "s.jsonl"))


def test_a_corrupt_reply_is_retried(tmp_path):
    port = ScriptedPort(tamper=_nth("PING", {1, 3, 4}))
    with _scripted(tmp_path, port, timeout_s=30.0) as box:
        t0 = time.monotonic()
        box.ping()                          # reply 1 corrupt, the retry's reply good
        box.ping()                          # replies 3 and 4 corrupt, the third try good
        assert time.monotonic() - t0 < 25.0   # retried on the corrupt line, not after a timeout
        assert port.sent.count("PING") == 5
        assert sum(f["event"] == "corrupt_reply" for f in box.faults) == 3
    fit = load_sync_log(tmp_path / "s.jsonl")
    assert fit.ping_host_s.size == 2        # the two answered PINGs are clock samples, the lost ones not


def test_a_reply_that_stays_corrupt_says_so(tmp_path):
    port = ScriptedPort(tamper=_nth("PING", set(range(1, 100))))
    with _scripted(tmp_path, port, timeout_s=30.0) as box:
        with pytest.raises(SyncBoxError, match="corrupt reply to PING") as exc:
            box.ping()
        assert "no reply" not in str(exc.value)
        assert box.status().get("state") == "IDLE"   # the link is still usable


def test_a_lost_start_or_stop_reply_is_recovered(tmp_path):
    """START/STOP are not repeatable, but the retry's NAK BAD_STATE names the state the first one reached."""
    port = ScriptedPort(tamper=lambda msg, lines: [_corrupt(x) for x in lines]
                        if msg.verb in ("START", "STOP") and port.sent.count(msg.verb) == 1 else lines)
    with _scripted(tmp_path, port, timeout_s=30.0) as box:
        box.arm()
        box.start()
        assert port.core.state == "RUNNING"
        assert box.wait_until(lambda b: b.latest_pulse is not None and b.latest_pulse.n >= 3, 60)
        reply = box.stop()
        assert port.core.state == "IDLE" and port.sent.count("STOP") == 2
        assert int(reply.get("n")) >= 3                # the total from STATUS, as STOP's ACK would have said
        assert sum(f["event"] == "corrupt_reply" for f in box.faults) == 2


@pytest.mark.parametrize("how", ["armed", "running"])
def test_closing_leaves_the_box_idle(tmp_path, how):
    """A session that ends without STOP (an error, Ctrl-C) STOPs and DISARMs the box on the way out."""
    port = ScriptedPort()
    with pytest.raises(KeyboardInterrupt):
        with _scripted(tmp_path, port) as box:
            box.arm()
            if how == "running":
                box.start()
            raise KeyboardInterrupt
    assert port.core.state == "IDLE"
    assert port.sent[-1] == "DISARM" and ("STOP" in port.sent) == (how == "running")


def test_a_refused_start_is_not_undone_on_close(tmp_path):
    port = ScriptedPort()
    with _scripted(tmp_path, port) as box:
        with pytest.raises(BoxRefusedError, match="refused START: BAD_STATE"):
            box.start()                      # not ARMed: the box did nothing, so there is nothing to undo
    assert port.sent == ["HELLO", "START"]


def _record_session_on(monkeypatch, tmp_path, port: ScriptedPort, **kw) -> dict:
    import cv2

    import capture.session

    video = tmp_path / "in.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (32, 24))
    for i in range(6):
        w.write(np.full((24, 32, 3), i * 20, np.uint8))
    w.release()
    monkeypatch.setattr(capture.session, "SyncBox", lambda name, **k: SyncBox(
        name, serial_factory=lambda *a: port, timeout_s=30.0, **k))
    return capture.session.record_session(str(video), tmp_path / "session", box_port="scripted", **kw)


def test_record_survives_failed_post_roll_pings_and_stops_the_box(tmp_path, monkeypatch):
    """Issue 15.5: a post-roll PING that fails does not lose the take nor leave the box RUNNING."""
    port = ScriptedPort(tamper=lambda msg, lines: [_corrupt(x) for x in lines]
                        if msg.verb == "PING" and "START" in port.sent else lines)
    res = _record_session_on(monkeypatch, tmp_path, port)
    assert res["frames"] == 6 and "corrupt_reply" in res["box"]["faults"]
    assert port.core.state == "IDLE" and port.sent[-1] == "STOP"


@pytest.mark.parametrize("when", ["pre-roll", "recording"])
def test_a_failed_or_interrupted_record_leaves_the_box_idle(tmp_path, monkeypatch, when):
    import capture.session

    if when == "pre-roll":   # every PING reply corrupt: the record fails before START
        port = ScriptedPort(tamper=lambda msg, lines: [_corrupt(x) for x in lines] if msg.verb == "PING" else lines)
        with pytest.raises(SyncBoxError, match="corrupt reply to PING"):
            _record_session_on(monkeypatch, tmp_path, port)
        assert "START" not in port.sent
    else:                    # a second Ctrl-C (an abort) in the middle of the take
        port = ScriptedPort()

        def aborted(*a, **k):
            raise KeyboardInterrupt
        monkeypatch.setattr(capture.session, "record", aborted)
        with pytest.raises(KeyboardInterrupt):
            _record_session_on(monkeypatch, tmp_path, port)
        assert "STOP" in port.sent
    assert port.core.state == "IDLE" and port.sent[-1] == "DISARM"
