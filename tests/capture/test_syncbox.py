"""The driver against the simulated box on a real pty: handshake, commands, drift, faults, the log."""
from __future__ import annotations

import json
import time

import numpy as np
import pytest

from capture.boxsim import BoxCore, FaultPlan, PtyBox
from capture.errors import BoxDisconnectedError, SyncBoxError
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
            assert box.wait_until(lambda b: b.latest_pulse is not None and b.latest_pulse.n >= 230, 5)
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
    # runs (the estimator itself is checked to < 1 ppm in test_clock.py).
    print(f"drift estimate {fit.drift_ppm:.2f} ppm (truth 100), offset error {truth_offset * 1e6:.0f} us")
    assert abs(fit.drift_ppm - 100.0) < 15.0
    assert abs(truth_offset) < 2e-3


def test_bad_checksums_and_dropped_lines_are_counted_not_fatal(tmp_path):
    with PtyBox(rate_hz=200, faults=FaultPlan(corrupt_every=7, drop_every=11)) as sim:
        with SyncBox(sim.port, log_path=tmp_path / "s.jsonl", timeout_s=0.5) as box:
            box.arm()
            box.start()
            box.wait_until(lambda b: b.latest_pulse is not None and b.latest_pulse.n > 150, 5)
            kinds = {f["event"] for f in box.faults}
    assert {"bad_line", "seq_gap", "pulse_gap"} <= kinds
    bad = [r for r in read_records(tmp_path / "s.jsonl") if "bad" in r]
    assert bad and all("checksum" in r["bad"] for r in bad)


def test_nak_and_timeouts_are_user_errors(tmp_path):
    with PtyBox() as sim:
        with SyncBox(sim.port, log_path=tmp_path / "s.jsonl", timeout_s=0.5) as box:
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
        with SyncBox(sim.port, log_path=tmp_path / "s.jsonl", timeout_s=0.3,
                     reconnect=ReconnectPolicy(attempts=3, initial_delay_s=0.02, max_delay_s=0.05)) as box:
            box.arm()
            box.start()
            time.sleep(0.6)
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
