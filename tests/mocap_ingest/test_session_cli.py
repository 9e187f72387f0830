"""What `simulate session`, `session list` and `session show` print for a person: the ids the next commands
need, a header over every table, columns that stay aligned, no Python reprs."""
from __future__ import annotations

import json
import re

from cli import main


def test_simulate_says_the_session_ids_and_the_next_command(tmp_path, capsys):
    out = tmp_path / "sim"
    assert main(["simulate", "session", str(out), "--sport", "boxing", "--athletes", "2", "--trials", "1",
                 "--no-static", "--seed", "2"]) == 0
    text = capsys.readouterr().out
    assert "2 trials, " in text and "-> 2 session folders under" in text
    ids = re.findall(r"^  (sim-boxing-2-Athlete0\d)  (\S+)$", text, flags=re.M)
    assert [i for i, _ in ids] == ["sim-boxing-2-Athlete01", "sim-boxing-2-Athlete02"]
    assert all((out / f"boxing-{i.rsplit('-', 1)[1]}" / "session.toml").is_file() for i, _ in ids)
    nxt = [line for line in text.splitlines() if line.startswith("next: sportscap ingest ")]
    assert nxt == [f"next: sportscap ingest {out / 'boxing-Athlete01'} {out / 'boxing-Athlete02'}"]

    assert main(["simulate", "session", str(out), "--sport", "boxing", "--athletes", "1", "--trials", "0",
                 "--no-static", "--force", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["session_ids"] == ["sim-boxing-0-Athlete01"]
    # one folder, said in the singular
    assert main(["simulate", "session", str(out), "--sport", "boxing", "--athletes", "1", "--trials", "1",
                 "--no-static", "--force"]) == 0
    assert "-> 1 session folder under" in capsys.readouterr().out


def test_session_list_and_show_have_headers_and_aligned_columns(tmp_path, capsys):
    out, store = tmp_path / "sim", str(tmp_path / "store")
    assert main(["simulate", "session", str(out), "--sport", "boxing", "--athletes", "1", "--trials", "1",
                 "--seed", "3"]) == 0
    assert main(["ingest", str(out / "boxing-Athlete01"), "--store", store]) == 0
    capsys.readouterr()

    assert main(["session", "list", "--store", store]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["session", "date", "athlete", "sport", "marker", "set", "trials"]
    assert lines[1].split()[0] == "sim-boxing-3-Athlete01" and lines[1].split()[-1] == "2"

    assert main(["session", "show", "sim-boxing-3-Athlete01", "--store", store]) == 0
    text = capsys.readouterr().out
    assert not re.search(r"[\[\]{}]", text), text
    lines = text.splitlines()
    head = next(i for i, line in enumerate(lines) if line.split()[:2] == ["trial", "rev"])
    rows = lines[head + 1:]
    assert len(rows) == 2 and {r.split()[2] for r in rows} == {"static", "motion"}
    # the trial ids differ in length; every column still starts at its header's place
    for col in ("rev", "kind", "subject", "sha256"):
        at = lines[head].index(col)
        assert all(r[at - 1] == " " and r[at] != " " for r in rows), (col, rows)

    empty = str(tmp_path / "empty-store")
    assert main(["ingest", str(tmp_path / "nothing.c3d"), "--store", empty]) == 1
    capsys.readouterr()
    assert main(["session", "list", "--store", empty]) == 0
    assert capsys.readouterr().out.startswith("no sessions in the store")
