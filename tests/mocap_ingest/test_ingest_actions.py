"""`mocap_ingest.actions` from Python: ingest and the session views return frozen dataclasses."""
from __future__ import annotations

import dataclasses

import pytest

from c3d_cases import write_simple
from core.errors import UserInputError


def test_ingest_and_session_actions(tmp_path):
    from mocap_ingest.actions import (SessionInit, SessionView, ingest, parse_label_map, session_init, session_list,
                                      session_show)
    from mocap_ingest.ingest import IngestReport

    folder = tmp_path / "s1"
    folder.mkdir()
    write_simple(folder / "walk.c3d")
    init = session_init(folder, sport="diving", athlete="A01", sex="female", marker_set="plug-in-gait-39")
    assert isinstance(init, SessionInit) and init.path == folder / "session.toml" and init.path.is_file()
    assert init.manifest.session_id == "s1" and init.to_dict()["path"] == str(init.path)
    with pytest.raises(dataclasses.FrozenInstanceError):
        init.path = tmp_path

    store = tmp_path / "store"
    report = ingest([folder], store=store)
    assert isinstance(report, IngestReport) and report.ok and [r.status for r in report.rows] == ["ingested"]
    [rec] = session_list(store=store)
    assert rec.session_id == "s1" and rec.athlete == "A01"
    view = session_show("s1", store=store)
    assert isinstance(view, SessionView) and [t.name for t in view.trials] == ["walk"]
    assert list(view.up_axes().values()) == [["walk"]] and view.to_dict()["session"]["session_id"] == "s1"

    assert parse_label_map(["A=B, C = D", "E=F"]) == {"A": "B", "C": "D", "E": "F"}
    with pytest.raises(UserInputError, match="not OLD=NEW"):
        ingest([folder], store=store, label_map=["nonsense"])
    with pytest.raises(UserInputError):
        ingest([folder], store=store, up_axis="sideways")
