"""`capture.actions` from Python: the box simulator, alignment and the Vicon tools return frozen dataclasses."""
from __future__ import annotations

import dataclasses
import inspect

import pytest

from core.errors import UserInputError


def test_simulate_box_serves_until_told_and_returns_what_it_served(tmp_path):
    from capture.actions import BoxSimulation, simulate_box
    from capture.boxsim import BoxParams, FaultPlan

    said = []
    sim = simulate_box(link=tmp_path / "box", report=lambda s, kind, *v: said.append((s, kind)),
                       should_stop=lambda: any(k == "ready" for _, k in said), drift_ppm=5.0)
    assert isinstance(sim, BoxSimulation) and sim.link == tmp_path / "box" and not sim.link.exists()
    assert said[0] == (sim, "ready")
    assert sim.params.rate_hz == BoxParams().rate_hz and sim.params.drift_ppm == 5.0
    assert sim.params.faults == FaultPlan()  # nothing given: the library's fault plan
    with pytest.raises(dataclasses.FrozenInstanceError):
        sim.link = tmp_path
    with pytest.raises(UserInputError, match="--rate must lie in"):
        simulate_box(rate_hz=0.0)


def test_align_returns_the_summary_and_the_csv(tmp_path):
    from capture.actions import Alignment, align
    from capture.boxsim import PtyBox
    from capture.camera import record
    from capture.syncbox import SyncBox
    from capture.testing import PacedBlankCamera

    session = tmp_path / "session"
    with PtyBox(rate_hz=120) as sim:
        with SyncBox(sim.port, log_path=session / "sync.jsonl") as box:
            box.arm(rate_hz=120)
            box.start()
            assert box.wait_until(lambda b: b.latest_pulse is not None, 60)
            record(PacedBlankCamera(20), session, box=box)
            box.stop()
    res = align(session)
    assert isinstance(res, Alignment) and res.path == session / "alignment.csv" and res.path.is_file()
    assert res.summary["frames"] == 20 and res.to_dict()["alignment"] == str(res.path)
    assert len(res.path.read_text().splitlines()) == 21


def test_vicon_send_and_listen(tmp_path):
    from capture.actions import LISTEN_SECONDS, ViconHeard, ViconSent, listen_vicon, send_vicon
    from capture.vicon_udp import ViconListener

    with ViconListener(0, host="127.0.0.1") as lis:
        sent = send_vicon("start", name="T01", to=f"127.0.0.1:{lis.port}", log=tmp_path / "tx.jsonl")
        got = lis.receive(30)
    assert isinstance(sent, ViconSent) and sent.action == "start" and sent.packet.name == "T01"
    assert got is not None and got[1] == sent.packet
    assert sent.to_dict() == {"to": f"127.0.0.1:{lis.port}", **sent.packet.to_dict()}
    with pytest.raises(UserInputError, match="'start' or 'stop'"):
        send_vicon("pause", name="T01", to="127.0.0.1:9")

    heard = listen_vicon(0, seconds=0.05)
    assert isinstance(heard, ViconHeard) and heard.packets == () and heard.rejected == 0 and heard.seconds == 0.05
    assert heard.to_dict() == {"port": 0, "packets": [], "rejected": 0}
    assert inspect.signature(listen_vicon).parameters["seconds"].default == LISTEN_SECONDS
    with pytest.raises(UserInputError, match="outside"):
        listen_vicon(70000, seconds=0.05)
