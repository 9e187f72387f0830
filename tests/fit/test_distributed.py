"""`fit.distributed` on a real distributed.LocalCluster (2 worker processes): the same fits as the
single-process path (ids, and arrays bitwise), a worker killed mid-run (its tasks rerun and reported), an
interrupted run resumed, `sportscap fit --workers 2` / `--all`."""
from __future__ import annotations

import os
import shutil
import signal
import time

import pytest

from body.testing import make_toy_smpl_arrays
from fit import FitConfig
from fit.distributed import fit_cluster
from fit.pipeline import fit_store
from simulate.synthetic_archive import write_synthetic_archive
from mocap_ingest.store import Store

# 2 athletes x 2 trials x 90 frames in chunks of 30: 2 calibrations, 12 chunk tasks, 4 fits
CFG = dict(calib_frames=10, calib_iters=3, anneal=(1.0, 0.25), chunk_frames=30)
ARRAYS = ("poses", "betas", "trans", "frame_valid", "marker_residual_mm", "outlier", "marker_anchors",
          "marker_points")


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    return write_synthetic_archive(tmp_path_factory.mktemp("archive"), make_toy_smpl_arrays(num_betas=4),
                                   athletes=2, trials_per_athlete=2, frames=90, seed=5)


@pytest.fixture(scope="module")
def model(archive):
    from body.loaders import load_body_arrays

    return load_body_arrays(str(archive.store.parent / "model.npz"))


@pytest.fixture(scope="module")
def local(archive, model, tmp_path_factory):
    """The single-process fits of a copy of the archive. One BLAS thread, as Dask workers run it: the numpy
    fitter is bitwise reproducible for a given BLAS thread count (threaded BLAS sums in another order)."""
    from threadpoolctl import threadpool_limits

    store = tmp_path_factory.mktemp("local") / "store"
    shutil.copytree(archive.store, store)
    with threadpool_limits(1):
        outcomes = [o for s in archive.sessions
                    for o in fit_store(store, s, layout=archive.layout, cfg=FitConfig(**CFG), model=model)]
    return store, outcomes


@pytest.fixture
def client(fresh_dask_client):
    """A cluster of this test's own: task keys are content hashes, so results a previous test left on the
    workers would answer this test's tasks without running them."""
    return fresh_dask_client


@pytest.fixture
def fresh(archive, tmp_path):
    store = tmp_path / "store"
    shutil.copytree(archive.store, store)
    return store


def _fits(store) -> dict[str, object]:
    from fit.fit_io import read_fit

    with Store.open(store, create=False) as st:
        return {r.trial_id: (r.fit_id, read_fit(st.fit_path(r.fit_id))) for r in st.fits()}


def _assert_same_fits(store, local):
    want = _fits(local[0])
    got = _fits(store)
    assert sorted(got) == sorted(want) and len(got) == 4
    for tid, (fit_id, fit) in want.items():
        assert got[tid][0] == fit_id, tid  # the same fit ids
        for name in ARRAYS:
            a, b = getattr(fit, name), getattr(got[tid][1], name)
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), (tid, name)  # bitwise


def _run(store, archive, model, client, **kw):
    return fit_cluster(store, archive.sessions, layout=archive.layout, cfg=FitConfig(**CFG), model=model,
                       client=client, **kw)


def test_cluster_fits_equal_the_single_process_ones(fresh, archive, model, local, client):
    rep = _run(fresh, archive, model, client)
    assert not rep.failed and not rep.retried
    assert [o.status for o in rep.outcomes] == ["fitted"] * 4
    assert [o.trial_id for o in rep.outcomes] == [o.trial_id for o in local[1]]  # store order
    assert rep.tasks["stage1"] == 2 and rep.tasks["chunks"] == 12 and rep.tasks["fits"] == 4
    _assert_same_fits(fresh, local)
    again = _run(fresh, archive, model, client)  # a re-run skips what is done: no task at all
    assert [o.status for o in again.outcomes] == ["unchanged"] * 4
    assert again.tasks["chunks"] == again.tasks["stage1"] == 0
    assert not list((fresh / "fitwork").rglob("chunk-*.npz"))  # finished trials leave no chunks


def test_an_interrupted_run_resumes(fresh, archive, model, local, client):
    saved = []

    def stop_after_five_chunks(kind, key):
        saved.append(kind)
        if saved.count("chunk") == 5:
            raise KeyboardInterrupt  # as Ctrl-C in the client

    with pytest.raises(KeyboardInterrupt):
        _run(fresh, archive, model, client, on_saved=stop_after_five_chunks)
    with Store.open(fresh, create=False) as st:  # consistent: every stored fit whole, nothing half-written
        assert st.verify().ok
        stored = len(st.fits())
    chunks_on_disk = len(list((fresh / "fitwork").rglob("chunk-*.npz")))
    assert chunks_on_disk >= 1 and stored < 4
    rep = _run(fresh, archive, model, client)
    assert not rep.failed
    # a calibration saved before the stop is reused (the other may not have run yet)
    assert rep.tasks["calibrations_reused"] >= 1 and rep.tasks["calibrations_reused"] + rep.tasks["stage1"] == 2
    assert rep.tasks["chunks_resumed"] >= 1
    assert rep.tasks["chunks"] + rep.tasks["chunks_resumed"] + 3 * (4 - rep.tasks["fits"]) == 12
    _assert_same_fits(fresh, local)


def test_a_killed_worker_is_retried_and_reported(fresh, archive, model, local, client):
    killed = []

    def kill_a_busy_worker(done, total):
        if killed:
            return
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # the first worker seen running one of our tasks
            busy = [a for a, keys in client.processing().items()
                    if any(str(k).startswith(("stage1-", "chunk-")) for k in keys)]
            if busy:
                pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                os.kill(pid, signal.SIGKILL)
                killed.append(busy[0])
                return
            time.sleep(0.01)

    rep = _run(fresh, archive, model, client, progress=kill_a_busy_worker)
    assert killed, "no worker was busy to be killed"
    assert not rep.failed and [o.status for o in rep.outcomes] == ["fitted"] * 4
    assert rep.retried and all("worker died 1 time(s)" in line for line in rep.retried), rep.retried
    _assert_same_fits(fresh, local)  # rerun tasks wrote nothing twice and changed nothing


def test_fit_command_with_workers_and_all(fresh, archive, local, capsys, monkeypatch):
    import cli
    from fit import config

    names = list(config.FitConfig.__dataclass_fields__)
    defaults = tuple(CFG.get(n, d) for n, d in zip(names, config.FitConfig.__init__.__defaults__))
    monkeypatch.setattr(config.FitConfig.__init__, "__defaults__", defaults)
    args = ["--store", str(fresh), "--body-model", str(archive.store.parent / "model.npz"),
            "--layout", str(archive.layout)]
    session = archive.sessions[0]
    assert cli.main(["fit", session, "--workers", "2", *args]) == 0
    out = capsys.readouterr().out
    assert out.count(": fitted -> fit-") == 4 and "cluster: 2 workers; 2 calibrations, 12 chunks computed" in out
    assert cli.main(["fit", "--all", "--workers", "2", *args]) == 0
    out = capsys.readouterr().out
    assert "4 trials already fitted with this config (unchanged)" in out and "fitted ->" not in out
    assert {tid: f[0] for tid, f in _fits(fresh).items()} == {o.trial_id: o.fit_id for o in local[1]}
    for bad, needle in ((["fit", session, "--all", *args], "not both"), (["fit", *args], "or give --all"),
                        (["fit", session, "--workers", "0", *args], "--workers must be >= 1")):
        assert cli.main(bad) == 2
        err = capsys.readouterr().err
        assert needle in err and len(err.strip().splitlines()) == 1, err
