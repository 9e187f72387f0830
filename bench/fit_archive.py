"""Benchmark of distributed fitting (issue 19): a simulated archive fitted by the single-process path, then on
a Dask LocalCluster of 1 and 2 worker processes (and more with --workers), with the scheduler's overhead per
task, the client's (single writer's) cost per fit, the bytes each trial moves, and a linear model of N workers.

Every pass fits a fresh copy of the same ingested store, with one BLAS thread in every process (what Dask
workers use), and the fits are checked to be bitwise equal across passes.
Run: python bench/fit_archive.py [--sessions 2 --athletes 3 --trials 2 --frames 120] [--workers 1 2] [--model-workers 50]
(the issue's 200 trials: --sessions 10 --athletes 5 --trials 4). The body model is the toy one
(body.testing.make_toy_smpl_arrays); the fit config a lighter stage 1 (--full-config: the library's).
"""
from __future__ import annotations

import argparse
import os
import pickle
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sessions", type=int, default=2)
    ap.add_argument("--athletes", type=int, default=3, help="per session")
    ap.add_argument("--trials", type=int, default=2, help="per athlete")
    ap.add_argument("--frames", type=int, default=120, help="per trial")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--no-local", action="store_true", help="skip the single-process pass")
    ap.add_argument("--model-workers", type=int, default=50)
    ap.add_argument("--full-config", action="store_true",
                    help="the library's FitConfig (default: the tests' lighter stage 1, so it runs in minutes here)")
    ap.add_argument("--bandwidth-mb-s", type=float, default=100.0,
                    help="assumed client link for the model (MB/s; 100 = ~1 Gb/s), not measured here")
    args = ap.parse_args()

    from threadpoolctl import threadpool_limits

    from body.loaders import load_body_arrays
    from body.testing import make_toy_smpl_arrays
    from fit import FitConfig
    from core.cluster import connect
    from fit.distributed import fit_cluster
    from fit.fit_io import read_fit, write_fit
    from fit.pipeline import fit_store
    from simulate.synthetic_archive import write_synthetic_archive
    from mocap_ingest.store import Store

    print(f"load average: {open('/proc/loadavg').read().split()[:3]}; {os.cpu_count()} CPUs")
    tmp = Path(tempfile.mkdtemp(prefix="fit-archive-"))
    t0 = time.perf_counter()
    ar = write_synthetic_archive(tmp / "archive", make_toy_smpl_arrays(num_betas=10), sessions=args.sessions,
                                 athletes=args.athletes, trials_per_athlete=args.trials, frames=args.frames, seed=1)
    bodies = args.sessions * args.athletes
    print(f"archive: {ar.trials} trials ({len(ar.sessions)} sessions x {args.athletes} athletes x {args.trials} "
          f"trials, {args.frames} frames each = {ar.frames} frames), {bodies} bodies; simulated + ingested in "
          f"{time.perf_counter() - t0:.1f} s")
    model = load_body_arrays(str(tmp / "archive" / "model.npz"))
    cfg = FitConfig() if args.full_config else FitConfig(calib_frames=10, calib_iters=3, anneal=(1.0, 0.25))
    print(f"fit config: {'the library defaults' if args.full_config else 'calib_frames=10 calib_iters=3 anneal=(1, 0.25)'}")

    def fresh(name: str) -> Path:
        d = tmp / name
        shutil.copytree(ar.store, d)
        return d

    def arrays(store: Path) -> dict:
        with Store.open(store, create=False) as st:
            return {r.fit_id: read_fit(st.fit_path(r.fit_id)).poses.tobytes() for r in st.fits()}

    results = {}
    if not args.no_local:
        store = fresh("local")
        t0 = time.perf_counter()
        with threadpool_limits(1):
            for s in ar.sessions:
                fit_store(store, s, layout=ar.layout, cfg=cfg, model=model)
        wall = time.perf_counter() - t0
        results["local"] = (wall, arrays(store))
        print(f"single process: {wall:.1f} s, {ar.trials / wall:.2f} trials/s, {ar.frames / wall:.0f} frames/s")

    tasks_per_run = None
    for n in args.workers:
        store = fresh(f"w{n}")
        t_start = time.perf_counter()
        client, cluster = connect(workers=n)
        t_up = time.perf_counter() - t_start
        try:
            client.wait_for_workers(n, timeout=300)
            t0 = time.perf_counter()
            rep = fit_cluster(store, ar.sessions, layout=ar.layout, cfg=cfg, model=model, client=client)
            wall = time.perf_counter() - t0
            # the scheduler's cost per task: many no-op tasks through the same cluster
            noop = 500
            t1 = time.perf_counter()
            client.gather(client.map(_noop, range(noop), pure=False))
            overhead = (time.perf_counter() - t1) / noop
        finally:
            client.close()
            cluster.close()
        assert not rep.failed, rep.failed
        tasks_per_run = rep.tasks["stage1"] + rep.tasks["chunks"] + rep.tasks["fits"]
        results[n] = (wall, arrays(store), overhead)
        print(f"{n} worker(s): {wall:.1f} s ({ar.trials / wall:.2f} trials/s, {ar.frames / wall:.0f} frames/s) for "
              f"{tasks_per_run} tasks; cluster start {t_up:.1f} s; scheduler round trip per no-op task "
              f"{overhead * 1000:.2f} ms")

    ref = next(iter(results.values()))[1]
    same = all(r[1] == ref for r in results.values())
    print(f"fits bitwise equal across all passes: {same} ({len(ref)} fits)")

    # the client's cost per fit (write_fit + Store.add_fit): the single writer
    with Store.open(fresh("writer"), create=False) as st, Store.open(tmp / f"w{args.workers[-1]}", create=False) as src:
        recs = src.fits()[:20]
        fits = [read_fit(src.fit_path(r.fit_id)) for r in recs]
        t0 = time.perf_counter()
        for r, f in zip(recs, fits):
            p = tmp / "one-fit.h5"
            write_fit(p, f)
            st.add_fit(r.trial_id, p, {**r.config, "bench": True}, r.summary, r.body_model_digest)
        writer = (time.perf_counter() - t0) / len(recs)
        trial_bytes = statistics.mean(len(pickle.dumps(st.load_trial(r.trial_id))) for r in recs)
        fit_bytes = statistics.mean(len(pickle.dumps(f)) for f in fits)
    print(f"client (single writer) per fit: {writer * 1000:.1f} ms; bytes per trial: {trial_bytes / 1e3:.0f} kB "
          f"to the workers, {fit_bytes / 1e3:.0f} kB of Fit back (+ the chunks, saved for resume)")

    # linear model: per-trial work on one worker from the 1-worker pass; limits of the client and the scheduler
    if 1 in results:
        w1 = results[1][0]
        per_trial = w1 / ar.trials                    # worker seconds per trial (incl. its stage-1 share)
        per_task = results[1][2]
        tasks_per_trial = tasks_per_run / ar.trials
        N = args.model_workers
        compute = per_trial / N                       # s per trial with N workers, if nothing else limits
        sched = per_task * tasks_per_trial             # scheduler is one process: tasks in series
        write = writer                                # the client writes each fit in series
        net = (trial_bytes + 2 * fit_bytes) / (args.bandwidth_mb_s * 1e6)  # in + back (chunks ~ the fit again)
        limit = max(compute, sched, write, net)
        what = {compute: "the workers' compute", sched: "the scheduler", write: "the single writer (client)",
                net: "the client's network link"}[limit]
        print(f"linear model, {N} workers: per trial compute {per_trial:.2f} s / {N} = {compute * 1000:.0f} ms; "
              f"scheduler {sched * 1000:.1f} ms; writer {write * 1000:.1f} ms; network {net * 1000:.1f} ms at "
              f"{args.bandwidth_mb_s:g} MB/s (assumed)")
        print(f"  -> {1 / limit:.1f} trials/s ({3600 / limit:,.0f} trials/h), limited by {what}; "
              f"ideal scaling stops near {per_trial / max(sched, write, net):.0f} workers")
        if 2 in results:
            print(f"  measured speed-up 1 -> 2 workers here: {results[1][0] / results[2][0]:.2f}x (2 cores, shared)")
    shutil.rmtree(tmp, ignore_errors=True)


def _noop(x):
    return x


if __name__ == "__main__":
    main()
