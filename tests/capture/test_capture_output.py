"""`capture record` / `capture align` as a person reads them: the box's faults as words, not Python reprs."""
from __future__ import annotations

import re

import cv2
import numpy as np

import cli
from capture.boxsim import FaultPlan, PtyBox


def test_record_and_align_name_the_faults_without_reprs(tmp_path, capsys):
    video = tmp_path / "in.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 60.0, (64, 48))
    for i in range(30):
        w.write(np.full((48, 64, 3), i * 8, np.uint8))
    w.release()
    session = tmp_path / "session"
    with PtyBox(rate_hz=120, faults=FaultPlan(corrupt_every=5)) as sim:
        assert cli.main(["capture", "record", "--camera", str(video), "--session", str(session),
                         "--box", sim.port]) == 0
    out = capsys.readouterr().out
    box = [line for line in out.splitlines() if line.startswith("box: ")]
    assert len(box) == 1 and not re.search(r"[\[\]{}']", box[0]), out
    assert not box[0].endswith("faults none")  # the corrupted lines are named
    assert cli.main(["capture", "align", str(session)]) == 0
    out = capsys.readouterr().out
    pulses = [line for line in out.splitlines() if line.startswith("pulses ")]
    assert len(pulses) == 1 and not re.search(r"[\[\]{}']", pulses[0]), out
    assert re.search(r"faults \w+ \d+", pulses[0]), pulses[0]  # 'faults crc 12': the event and its count
