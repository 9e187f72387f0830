"""Benchmark of distributed fitting and ingest (issue 19): a simulated archive fitted by the single-process path,
then on a Dask LocalCluster of 1 and 2 worker processes (and more with --workers), with the scheduler's overhead
per task, the client's (single writer's) cost per fit, the bytes each trial moves, and a linear model of N
workers; then the archive's C3D files ingested single-process and with --ingest-workers (1 2 4) workers, with
the same figures for ingest; then where `priors build` spends its time on the fitted archive (reading the fits,
binning, moments, PCA, evaluation, writing) and whether reading the fits on 2 workers is faster.

Every pass fits a fresh copy of the same ingested store, with one BLAS thread in every process (what Dask
workers use), and the fits are checked to be bitwise equal across passes.
Run: python bench/fit_archive.py [--sessions 2 --athletes 3 --trials 2 --frames 120] [--workers 1 2]
     [--ingest-workers 1 2 4] [--model-workers 50]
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
    ap.add_argument("--ingest-workers", type=int, nargs="*", default=[1, 2, 4])
    ap.add_argument("--ingest-dir", help="ingest this folder's C3D files (a subfolder a session) instead of the "
                    "simulated archive's, e.g. ../shared/data/c3d")
    ap.add_argument("--ingest-only", action="store_true", help="only the ingest passes (no fitting, no priors build)")
    ap.add_argument("--read-workers", type=int, default=2, help="workers for the parallel read of the fits")
    ap.add_argument("--model-workers", type=int, default=50)
    ap.add_argument("--full-config", action="store_true",
                    help="the library's FitConfig (default: the tests' lighter stage 1, so it runs in minutes here)")
    ap.add_argument("--bandwidth-mb-s", type=float, default=100.0,
                    help="assumed client link for the model (MB/s; 100 = ~1 Gb/s), not measured here")
    args = ap.parse_args()

    from threadpoolctl import threadpool_limits

    from body.loaders import load_body_arrays
    from body.testing import make_toy_smpl_arrays
    from core.cluster import local_client
    from fit import FitConfig
    from fit.distributed import fit_cluster
    from fit.fit_io import read_fit, write_fit
    from fit.pipeline import fit_store
    from simulate.synthetic_archive import write_synthetic_archive
    from mocap_ingest.store import Store

    print(f"load average: {_load()}; {os.cpu_count()} CPUs")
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

    if args.ingest_only:
        bench_ingest(tmp, ar, args)
        shutil.rmtree(tmp, ignore_errors=True)
        return
    results = {}

    tasks_per_run = None
    for n in args.workers:
        store = fresh(f"w{n}")
        t_start = time.perf_counter()
        with local_client(n) as client:
            t_up = time.perf_counter() - t_start
            t0 = time.perf_counter()
            rep = fit_cluster(store, ar.sessions, layout=ar.layout, cfg=cfg, model=model, client=client)
            wall = time.perf_counter() - t0
            # the scheduler's cost per task: many no-op tasks through the same cluster
            noop = 500
            t1 = time.perf_counter()
            client.gather(client.map(_noop, range(noop), pure=False))
            overhead = (time.perf_counter() - t1) / noop
        assert not rep.failed, rep.failed
        tasks_per_run = rep.tasks["stage1"] + rep.tasks["chunks"] + rep.tasks["fits"]
        results[n] = (wall, arrays(store), overhead)
        print(f"{n} worker(s): {wall:.1f} s ({ar.trials / wall:.2f} trials/s, {ar.frames / wall:.0f} frames/s) for "
              f"{tasks_per_run} tasks; cluster start {t_up:.1f} s; scheduler round trip per no-op task "
              f"{overhead * 1000:.2f} ms")

    # after the cluster passes: with it first, the 2-worker pass measured 34 s instead of 14-17 s (this process,
    # the scheduler's and the client's, had fitted with the solver's thread pool; not pinned down further)
    if not args.no_local:  # the same fits in this one process (the solver on 2 threads), for comparison
        store = fresh("local")
        t0 = time.perf_counter()
        with threadpool_limits(1):
            for s in ar.sessions:
                fit_store(store, s, layout=ar.layout, cfg=cfg, model=model)
        wall = time.perf_counter() - t0
        results["local"] = (wall, arrays(store))
        print(f"single process: {wall:.1f} s, {ar.trials / wall:.2f} trials/s, {ar.frames / wall:.0f} frames/s")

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
    if args.ingest_workers:
        bench_ingest(tmp, ar, args)
    bench_priors_build(tmp / f"w{args.workers[-1]}", tmp, args)
    shutil.rmtree(tmp, ignore_errors=True)


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _noop(x):
    return x


def _ingested(report) -> list[tuple]:
    """What an ingest decided per file (compared across passes)."""
    return [(r.path, r.status, r.sha256, r.error, tuple((t.trial_id, t.revision) for t in r.trials),
             tuple(d.get("up_axis_found") for d in r.details)) for r in report.results]


def bench_ingest(tmp: Path, ar, args) -> None:
    """The archive's C3D files into a fresh store: single-process, then parsed on 1, 2, 4 workers."""
    from distributed import get_task_stream

    import mocap_ingest.distributed as dist
    import mocap_ingest.ingest as ingest_mod
    from core.cluster import local_client
    from mocap_ingest.ingest import ingest_paths
    from mocap_ingest.store import Store

    base = Path(args.ingest_dir) if args.ingest_dir else tmp / "archive" / "c3d"
    folders = sorted(p for p in base.iterdir() if p.is_dir())  # a folder a session
    files = sorted(f for d in folders for f in d.rglob("*") if f.suffix.lower() == ".c3d")
    mb = sum(f.stat().st_size for f in files) / 1e6
    print(f"\ningest: {len(files)} C3D files of {base}, {mb:.1f} MB, {len(folders)} sessions (load average {_load()})")
    t0 = time.perf_counter()
    with Store.open(tmp / "ingest-local") as st:
        ref = ingest_paths(folders, st)
    serial = time.perf_counter() - t0
    print(f"single process (one sandboxed parser): {serial:.1f} s, {len(files) / serial:.1f} files/s "
          f"(load average {_load()})")
    writes: list[float] = []
    real_job = ingest_mod.ingest_job  # what store_job calls for each file, on the client

    def timed_job(*a, **kw):  # the client's share: writing each file into the store
        t = time.perf_counter()
        try:
            return real_job(*a, **kw)
        finally:
            writes.append(time.perf_counter() - t)

    ingest_mod.ingest_job = timed_job
    out = {}
    datas = [f.read_bytes() for f in files]
    try:
        for n in args.ingest_workers:
            with local_client(n) as client:
                # each worker's parser process started (as after its first file): one parse on each
                client.gather([client.submit(dist._parse, datas[0], False, (), None, None, workers=[w], pure=False)
                               for w in client.scheduler_info()["workers"]])
                writes.clear()
                with Store.open(tmp / f"ingest-w{n}") as st, get_task_stream(client) as ts:
                    t0 = time.perf_counter()
                    rep = dist.ingest_cluster(folders, st, client=client)
                    wall = time.perf_counter() - t0
                parse_s = [sum(s["stop"] - s["start"] for s in t["startstops"] if s["action"] == "compute")
                           for t in ts.data if str(t["key"]).startswith("parse-")]
                t1 = time.perf_counter()  # the scheduler's cost per ingest task: a task carrying a file's bytes
                client.gather(client.map(len, datas, pure=False))
                per_task = (time.perf_counter() - t1) / len(datas)
            same = _ingested(rep) == _ingested(ref)
            out[n] = (wall, statistics.mean(parse_s), per_task, statistics.mean(writes))
            print(f"{n} worker(s): {wall:.1f} s, {len(files) / wall:.1f} files/s; same results as single process: "
                  f"{same}; parse per file on a worker {statistics.mean(parse_s) * 1000:.1f} ms; client write per "
                  f"file {statistics.mean(writes) * 1000:.1f} ms; scheduler round trip per task with a file's bytes "
                  f"{per_task * 1000:.2f} ms (load average {_load()})")
            assert same, "the cluster ingest differs from the single-process one"
    finally:
        ingest_mod.ingest_job = real_job
    if 1 in out:
        with Store.open(tmp / "ingest-local", create=False) as st:
            parsed_b = statistics.mean(len(pickle.dumps(st.load_trial(t.trial_id))) for t in st.trials())
        file_b = mb * 1e6 / len(files)
        wall1, parse, per_task, write = out[1]
        N = args.model_workers
        per_file = wall1 / len(files)       # one worker: parse + transfer, the client's writes overlapping
        compute = per_file / N
        sched = 2 * per_task                 # parse + evidence task per file
        net = (file_b + parsed_b) / (args.bandwidth_mb_s * 1e6)
        limit = max(compute, sched, write, net)
        what = {compute: "the workers' parsing", sched: "the scheduler", write: "the single writer (client)",
                net: "the client's network link"}[limit]
        print(f"linear model, {N} workers: per file {per_file * 1000:.0f} ms on one worker / {N} = "
              f"{compute * 1000:.1f} ms; scheduler {sched * 1000:.1f} ms (2 tasks); writer {write * 1000:.1f} ms; "
              f"network {net * 1000:.2f} ms ({file_b / 1e3:.0f} kB in, {parsed_b / 1e3:.0f} kB back) at "
              f"{args.bandwidth_mb_s:g} MB/s (assumed)")
        print(f"  -> {1 / limit:.0f} files/s, limited by {what}; ideal scaling stops near "
              f"{per_file / max(sched, write, net):.0f} workers")
        for n in sorted(out):
            if n != 1:
                print(f"  measured speed-up 1 -> {n} workers here: {wall1 / out[n][0]:.2f}x (2 cores, shared)")


def _read_one(fit_path: str, rec, trial):
    from fit import read_fit
    from priors.sources import _sequence_from_fit

    return _sequence_from_fit(rec, trial, read_fit(fit_path))


def bench_priors_build(store_src: Path, tmp: Path, args) -> None:
    """Where `priors build --store` spends its time on the archive's fits, and a parallel read of the fits."""
    import cProfile
    import pstats

    from core.cluster import local_client
    from mocap_ingest.store import Store
    from priors.artifact import write_artifact
    from priors.bins import BinningConfig
    from priors.build import BuildConfig, build_prior
    from priors.sources import sequences_from_store
    from priors.taxonomy import load_taxonomy

    store = tmp / "priors-store"
    shutil.copytree(store_src, store)
    with Store.open(store, create=False) as st:  # the simulated sessions name no sport: call them diving here
        with st._transaction() as con:
            con.execute("UPDATE sessions SET sport = 'diving'")
        n_fits = len(st.fits())
    tax = load_taxonomy("diving")
    # the simulated trials carry no events: every kept frame in the taxonomy's first sub-motion (--default-label)
    cfg = BuildConfig(name="bench", version="1.0.0", binning=BinningConfig(default_label=tax.submotions[0]))
    print(f"\npriors build over the {n_fits} stored fits (load average {_load()})")
    t0 = time.perf_counter()
    seqs = sequences_from_store(store, "diving")
    t_read = time.perf_counter() - t0
    frames = sum(s.num_frames for s in seqs)
    t0 = time.perf_counter()
    result = build_prior(seqs, tax, cfg, None)
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    write_artifact(result.artifact, tmp / "bench.prior")
    t_write = time.perf_counter() - t0
    total = t_read + t_build + t_write
    print(f"reading the fits {t_read:.2f} s ({t_read / n_fits * 1000:.1f} ms per fit), building {t_build:.2f} s, "
          f"writing {t_write:.2f} s: {total:.2f} s for {frames} frames (load average {_load()})")
    prof = cProfile.Profile()
    prof.runcall(build_prior, seqs, tax, cfg, None)
    stats = pstats.Stats(prof)
    cum = {f"{func[0].rsplit('/', 1)[-1]}:{func[2]}": v[3] for func, v in stats.stats.items()}
    whole = cum.get("build.py:build_prior", 0.0) or 1e-9
    parts = {"binning (labels, quality gate)": cum.get("bins.py:bin_sequences", 0.0),
             "continuity references": cum.get("build.py:_references", 0.0),
             "PCA fits": cum.get("pca.py:fit_moments", 0.0),
             "evaluation (held-out)": cum.get("evaluate.py:evaluate_spaces", 0.0)}
    parts["moments and the rest"] = max(whole - sum(parts.values()), 0.0)
    print("  inside the build (cProfile shares): " + ", ".join(f"{k} {100 * v / whole:.0f}%" for k, v in parts.items()))
    n = args.read_workers
    with Store.open(store, create=False) as st:
        items = [(str(st.fit_path(r.fit_id)), r, st.trial(r.trial_id, r.revision)) for r in st.latest_fits().values()]
    with local_client(n) as client:
        client.gather(client.map(_read_one, *zip(*items[:n]), pure=False))  # imports loaded on the workers
        t0 = time.perf_counter()
        got = client.gather(client.map(_read_one, *zip(*items), pure=False))
        t_par = time.perf_counter() - t0
    t0 = time.perf_counter()
    mine = [_read_one(*it) for it in items]
    t_ser = time.perf_counter() - t0
    seq_b = statistics.mean(len(pickle.dumps(s)) for s in mine)
    same = all(a.poses.tobytes() == b.poses.tobytes() for a, b in zip(got, mine))
    print(f"  reading the {len(items)} fits: here {t_ser:.2f} s; on {n} workers (the store's files read by the "
          f"workers, the sequences sent back, {seq_b / 1e3:.0f} kB each) {t_par:.2f} s; same sequences: {same} "
          f"(load average {_load()})")


if __name__ == "__main__":
    main()
