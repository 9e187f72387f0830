"""Vicon Nexus remote trigger over UDP: packet format, loopback send/receive, record --vicon / --follow-vicon."""
from __future__ import annotations

import json
import socket
import threading
import time

import cv2
import numpy as np
import pytest

import cli
from capture.vicon_udp import (TriggerPacket, ViconListener, ViconPacketError, ViconTrigger, ViconTriggerError,
                               decode_packet, encode_packet, parse_address)
from core.errors import UserInputError

NEXUS_ANNOUNCEMENT = (b'<?xml version="1.0" encoding="UTF-8" standalone="no" ?>\n<CaptureStart>\n'
                      b'  <Name VALUE="Dive03"/>\n  <Notes VALUE=""/>\n  <Description VALUE=""/>\n'
                      b'  <DatabasePath VALUE="D:/Lab/Diving/Session 1/"/>\n  <Delay VALUE="40"/>\n'
                      b'  <PacketID VALUE="5150"/>\n  <HostName VALUE="VICON-PC"/>\n  <ProcessID VALUE="4242"/>\n'
                      b'  <Timecode VALUE="10:02:03:04"/>\n</CaptureStart>\x00\x00   ')


def test_packets_round_trip_and_escape():
    start = TriggerPacket("start", 'Dive "01" & <pike>', 7, "D:/Lab/S1/", 25, "n", "d")
    data = encode_packet(start)
    assert data.startswith(b'<?xml version="1.0" encoding="UTF-8" standalone="no" ?><CaptureStart>')
    assert b"&amp;" in data and b"&lt;pike&gt;" in data
    assert decode_packet(data) == start
    stop = TriggerPacket("stop", "Dive01", 8, "D:/Lab/S1/", result="CANCEL")
    assert b'<CaptureStop RESULT="CANCEL">' in encode_packet(stop) and decode_packet(encode_packet(stop)) == stop
    nexus = decode_packet(NEXUS_ANNOUNCEMENT)
    assert (nexus.kind, nexus.name, nexus.delay_ms, nexus.packet_id, nexus.host_name, nexus.timecode) == \
        ("start", "Dive03", 40, 5150, "VICON-PC", "10:02:03:04")
    done = decode_packet(b'<CaptureComplete RESULT="SUCCESS"><Name VALUE="Dive03"/><PacketID VALUE="5151"/>'
                         b'</CaptureComplete>')
    assert done.kind == "stop" and done.result == "SUCCESS" and done.delay_ms == 0


@pytest.mark.parametrize("data, match", [
    (b"hello", "not an XML trigger document"),
    (b"<Other><PacketID VALUE='1'/></Other>", "unknown trigger document <Other>"),
    (b"<CaptureStart><Name VALUE='x'/></CaptureStart>", "without PacketID"),
    (b"<CaptureStart><PacketID VALUE='x1'/></CaptureStart>", "PacketID 'x1' is not an integer"),
    (b'<?xml version="1.0"?><!DOCTYPE a [<!ENTITY e "x">]><CaptureStart/>', "DOCTYPE"),
])
def test_malformed_packets_are_refused(data, match):
    with pytest.raises(ViconPacketError, match=match):
        decode_packet(data)


def test_addresses():
    assert parse_address("255.255.255.255:30") == ("255.255.255.255", 30)
    assert parse_address("vicon-pc") == ("vicon-pc", 30)
    for bad, match in (("host:abc", "not a number"), (":30", "expected HOST:PORT"), ("h:70000", "outside")):
        with pytest.raises(UserInputError, match=match):
            parse_address(bad)
    with pytest.raises(ViconTriggerError, match="cannot be resolved"):
        ViconTrigger("no-such-host.invalid:30")
    with pytest.raises(UserInputError, match="outside"):
        ViconListener(99999)
    with ViconTrigger("127.0.0.1:9") as trig, pytest.raises(UserInputError, match="must not be empty"):
        trig.start(" ")


def test_trigger_to_listener_over_loopback(tmp_path):
    """Each packet goes out 3 times with one id; the listener hands it over once, skips junk, logs both ends."""
    with ViconListener(0, host="127.0.0.1", log_path=tmp_path / "rx.jsonl") as lis, \
            ViconTrigger(f"127.0.0.1:{lis.port}", log_path=tmp_path / "tx.jsonl", repeats=3) as trig:
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM).sendto(b"junk", ("127.0.0.1", lis.port))
        a = trig.start("Dive01", database_path="D:/S1")
        b = trig.stop("Dive01", database_path="D:/S1")
        got = [lis.receive(2.0) for _ in range(2)]
        assert lis.receive(0.2) is None  # the repeats were dropped
        assert [g[1] for g in got] == [a, b] and b.packet_id == a.packet_id + 1 and lis.rejected == 1
        with pytest.raises(ViconTriggerError, match="no Vicon capture start packet"):
            lis.wait_for("start", 0.2)
    tx = [json.loads(line) for line in (tmp_path / "tx.jsonl").read_text().splitlines()]
    rx = [json.loads(line) for line in (tmp_path / "rx.jsonl").read_text().splitlines()]
    assert tx[0]["format"] == "sportscap.viconlog" and [r["packet"]["kind"] for r in tx[1:]] == ["start", "stop"]
    assert [r.get("bad", r.get("packet", {}).get("kind")) for r in rx[1:]][1:] == ["start", "stop"]
    assert "not an XML" in rx[1]["bad"]
    # a later run (a new trigger) starts above the ids an earlier one used: Nexus ignores a repeated id
    with ViconTrigger("127.0.0.1:9", repeats=1) as first:
        last = [first.start("a").packet_id, first.stop("a").packet_id][-1]
    time.sleep(0.01)
    with ViconTrigger("127.0.0.1:9", repeats=1) as second:
        assert second.start("b").packet_id > last


def _video(path, n, fps=30.0):
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (32, 24))
    for i in range(n):
        w.write(np.full((24, 32, 3), i % 250, np.uint8))
    w.release()
    return path


def test_record_triggers_nexus(tmp_path, capsys):
    video = _video(tmp_path / "in.avi", 10)
    with ViconListener(0, host="127.0.0.1") as lis:
        assert cli.main(["capture", "record", "--camera", str(video), "--session", str(tmp_path / "Dive07"),
                         "--vicon", f"127.0.0.1:{lis.port}", "--vicon-path", "D:/S1", "--json"]) == 0
        res = json.loads(capsys.readouterr().out)
        (_, start), (_, stop) = lis.receive(1.0), lis.receive(1.0)
    v = res["vicon"]
    assert res["frames"] == 10 and (start.kind, stop.kind) == ("start", "stop") and start.name == "Dive07"
    assert (v["start_packet_id"], v["stop_packet_id"]) == (start.packet_id, stop.packet_id)
    assert stop.result == "SUCCESS" and start.database_path == "D:/S1" and v["stop_host_s"] > v["start_host_s"]
    stamps = np.loadtxt(tmp_path / "Dive07" / "frames.csv", delimiter=",", skiprows=1)
    assert v["start_host_s"] <= stamps[0, 1] and stamps[-1, 1] <= v["stop_host_s"]  # the capture spans the frames
    assert cli.main(["capture", "record", "--camera", str(video), "--session", str(tmp_path / "x"),
                     "--vicon", "127.0.0.1:9", "--follow-vicon", "9"]) == 2
    assert "not both" in capsys.readouterr().err


def _wait_for(cond, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.01)


def test_record_follows_nexus(tmp_path, capsys):
    """Nexus starts, the camera (a 10 s file read at its fps) records; Nexus stops a few frames in: so does it.

    "Nexus" acts on what the recording has done (listening, frames written), not on timers, so a busy host
    cannot reorder it."""
    video = _video(tmp_path / "in.avi", 300)
    probe = ViconListener(0, host="127.0.0.1")
    port = probe.port
    probe.close()
    log, partial = tmp_path / "s" / "vicon.jsonl", tmp_path / "s" / "frames.csv.partial"

    def nexus():
        with ViconTrigger(f"127.0.0.1:{port}", first_packet_id=100) as trig:
            _wait_for(log.exists)          # the listener opens its log once the port is bound
            trig.start("Dive09")
            _wait_for(lambda: partial.exists() and partial.read_text().count("\n") >= 4)  # header + 3 frames
            trig.stop("Dive09")

    th = threading.Thread(target=nexus)
    th.start()
    try:
        assert cli.main(["capture", "record", "--camera", str(video), "--session", str(tmp_path / "s"),
                         "--follow-vicon", str(port), "--follow-timeout", "10", "--json"]) == 0
    finally:
        th.join()
    res = json.loads(capsys.readouterr().out)
    v = res["vicon"]
    assert v["stopped_by"] == "vicon" and v["name"] == "Dive09" and (v["start_packet_id"], v["stop_packet_id"]) == (100, 101)
    assert 3 <= res["frames"] < 300, res["frames"]  # stopped by Nexus, not by the end of the file
    assert cli.main(["capture", "record", "--camera", str(video), "--session", str(tmp_path / "t"),
                     "--follow-vicon", str(port), "--follow-timeout", "0.3"]) == 1
    err = capsys.readouterr().err
    assert "no Vicon capture start packet" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "t" / "frames.csv").exists()
