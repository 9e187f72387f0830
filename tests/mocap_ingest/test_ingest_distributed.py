"""`mocap_ingest.distributed` on a real distributed.LocalCluster (2 worker processes): the store equals the
single-process ingest's (trial ids, revisions, sha256, session up axes, arrays), a damaged file fails alone
with the same one-line error, a worker killed mid-run (its parse rerun and reported), an interrupted run
resumed, `sportscap ingest --workers 2`."""
from __future__ import annotations

import os
import random
import shutil
import signal
import threading
import time

import numpy as np
import pytest

from c3d_cases import standing_body, write_simple
from mocap_ingest.distributed import ingest_cluster
from mocap_ingest.ingest import ingest_paths
from mocap_ingest.store import Store
from mocap_ingest.store.arrays import read_trial_h5


def _still(m: np.ndarray) -> np.ndarray:
    """The body standing where it is at frame 0 (standing_body walks at 2.5 m/s: never 'upright' evidence)."""
    out = m.copy()
    out[:, :, 0] = m[:1, :, 0]
    return out


def _z_up(m: np.ndarray) -> np.ndarray:
    """The same body in a Z-up lab: (x, y, z) -> (x, -z, y)."""
    return np.stack([m[..., 0], -m[..., 2], m[..., 1]], axis=-1)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Three sessions: day001 has a static trial (it decides the axis), day002 is Z-up with motion trials only
    (decided jointly) and a damaged file, day003 holds a copy of a day001 file's bytes."""
    root = tmp_path_factory.mktemp("c3d")
    for d in ("day001", "day002", "day003"):
        (root / d).mkdir()
    write_simple(root / "day001" / "A01_static.c3d", T=40, markers=_still(standing_body(40, seed=1)))
    for k in (1, 2):
        write_simple(root / "day001" / f"A01_walk{k}.c3d", T=60, markers=standing_body(60, seed=10 + k))
        write_simple(root / "day002" / f"B01_run{k}.c3d", T=60, markers=_z_up(standing_body(60, seed=20 + k)))
    bad = write_simple(root / "day002" / "B01_broken.c3d", T=60).read_bytes()
    rng = random.Random(1)  # the parameter section garbled: ezc3d itself refuses it (in the parser process)
    bad = bad[:516] + bytes(rng.randrange(256) for _ in range(508)) + bad[1024:]
    (root / "day002" / "B01_broken.c3d").write_bytes(bad)
    write_simple(root / "day003" / "C01_walk.c3d", T=60, markers=standing_body(60, seed=31))
    shutil.copy(root / "day001" / "A01_walk1.c3d", root / "day003" / "C01_copy.c3d")
    return [root / d for d in ("day001", "day002", "day003")]


def _snapshot(store_dir) -> dict:
    """Everything the ingest decided, per trial revision (the store's own timestamps left out)."""
    out = {}
    with Store.open(store_dir, create=False) as st:
        for r in st.trials(all_revisions=True):
            d = r.summary["details"]
            arr = read_trial_h5(r.array_path)
            out[(r.trial_id, r.revision)] = (r.sha256, r.name, r.kind, r.frames, d["up_axis_found"],
                                             d["up_axis_session"], r.summary["options"], arr.markers.tobytes())
    return out


def _results(report) -> list[tuple]:
    return [(r.path, r.status, r.sha256, r.error, tuple(t.trial_id for t in r.trials)) for r in report.results]


@pytest.fixture(scope="module")
def serial(files, tmp_path_factory):
    store = tmp_path_factory.mktemp("serial") / "store"
    with Store.open(store) as st:
        report = ingest_paths(files, st)
    return store, report


@pytest.fixture(scope="module")
def client(dask_client):
    return dask_client


def _ingest(store_dir, files, client, **kw):
    with Store.open(store_dir) as st:
        return ingest_cluster(files, st, client=client, **kw)


def test_serial_reference_is_what_the_tests_say(serial):
    store, report = serial
    assert [r.status for r in report.results].count("failed") == 1
    (bad,) = report.failed
    assert bad.path.endswith("B01_broken.c3d") and "parser error" in bad.error
    snap = _snapshot(store)
    axes = {}
    for (tid, _), v in snap.items():
        axes.setdefault(tid.split("/")[0], set()).add((v[4], v[5]["how"]))
    # write_c3d stores the Y-up body Z-up (the C3D habit); the rotated session's body ends up -Y; one frame each
    assert {s: {a for a, _ in v} for s, v in axes.items()} == {"day001": {"+Z"}, "day002": {"-Y"}, "day003": {"+Z"}}
    assert all(len(v) == 1 for v in axes.values()), axes
    (how1,), (how2,) = ({h for _, h in axes[s]} for s in ("day001", "day002"))
    assert "static" in how1 and how2.startswith("jointly over 2 trials"), (how1, how2)  # the two ways to decide


def test_cluster_ingest_equals_the_single_process_one(files, serial, client, tmp_path):
    rep = _ingest(tmp_path / "store", files, client)
    assert _results(rep) == _results(serial[1])          # statuses, sha256, trial ids, the one-line error
    assert [r.rows for r in [rep]] == [serial[1].rows]
    assert _snapshot(tmp_path / "store") == _snapshot(serial[0])
    assert rep.workers == 2 and not rep.retried
    assert rep.parsed_on_cluster == 7                     # 8 files, the copy is the same bytes: one parse
    again = _ingest(tmp_path / "store", files, client)    # a re-run sends nothing to the workers
    assert again.parsed_on_cluster == 1                   # only the damaged file, which is never stored
    assert [r.status for r in again.results if r.ok] == ["unchanged"] * 7
    assert [r.error for r in again.failed] == [r.error for r in serial[1].failed]


def test_an_interrupted_run_resumes(files, serial, client, tmp_path):
    written = []

    def stop_after_three(job):
        written.append(job.path)
        if len(written) == 3:
            raise KeyboardInterrupt  # as Ctrl-C in the client

    with pytest.raises(KeyboardInterrupt):
        _ingest(tmp_path / "store", files, client, on_written=stop_after_three)
    with Store.open(tmp_path / "store", create=False) as st:
        assert st.verify().ok and len(st.trials()) == 3
    rep = _ingest(tmp_path / "store", files, client)
    assert rep.parsed_on_cluster == 7 - 3  # what was stored is not parsed again
    assert [r.status for r in rep.results].count("unchanged") == 3
    assert _snapshot(tmp_path / "store") == _snapshot(serial[0])


def test_a_killed_worker_is_retried_and_reported(files, serial, fresh_dask_client, tmp_path):
    # cold workers: their first parse starts the parser process, long enough to be caught
    client = fresh_dask_client
    killed = []

    def kill_a_busy_worker():
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not killed:
            busy = [a for a, keys in client.processing().items() if any(str(k).startswith("parse-") for k in keys)]
            if busy:
                pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                os.kill(pid, signal.SIGKILL)
                killed.append(busy[0])
            time.sleep(0.005)

    killer = threading.Thread(target=kill_a_busy_worker, daemon=True)
    killer.start()
    rep = _ingest(tmp_path / "store", files, client)
    killer.join()
    assert killed, "no worker was busy to be killed"
    assert rep.retried and all("worker died 1 time(s)" in line for line in rep.retried), rep.retried
    assert _results(rep) == _results(serial[1])
    assert _snapshot(tmp_path / "store") == _snapshot(serial[0])  # parsed again, written once


def test_ingest_command_with_workers(files, serial, tmp_path, capsys):
    import cli

    assert cli.main(["ingest", *map(str, files), "--store", str(tmp_path / "store"), "--workers", "2"]) == 1
    captured = capsys.readouterr()
    assert "cluster: 2 workers parsed the files" in captured.out
    (want,) = serial[1].failed
    assert f"failed: {want.error}" in captured.err and "1 of 8 files failed" in captured.err
    assert "info:" not in captured.err, captured.err  # Dask's own chatter is not the user's business
    assert _snapshot(tmp_path / "store") == _snapshot(serial[0])
    assert cli.main(["ingest", str(files[0]), "--store", str(tmp_path / "s2"), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert "--workers must be >= 1" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "s2").exists()  # refused before the store is opened
