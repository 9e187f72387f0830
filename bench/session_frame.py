"""Session frame and one body per person, on simulated sessions ingested and fitted through the store.

    python bench/session_frame.py --data /tmp/sf             # simulate once into --data, ingest, fit, print
    python bench/session_frame.py --data /tmp/sf --skip-fit  # only the up-axis table

1. Up axis: gymnastics sessions (a standing static trial, multiple somersaults of 2 and 3 turns landing in
   a pit, a floor roll) and diving sessions without a static trial, each in labs with +Z, +Y and -Z up,
   their session.toml stating no up_axis. Per session: trials stored in a frame other than the lab's.
2. Rigid marker pair mismatch (`fit.bodies`) within one person and between people: the figures behind
   its tolerance.
3. One body: three simulated people of clearly different heights (1.50, 1.70, 1.90 m), a static and a
   handspring trial each, written unprefixed and loose into one folder (`ingest raw/`), then `fit` of the
   folder's session: per trial the residual p95 (mm) and how many trials stage 1 calibrated it with.

The data is generated once (it needs the simulator's `moves`/`up_axis`/`heights`); the ingest and fit run
with whatever sportscap is first on sys.path (this checkout), so the same data measures older code too.
"""
from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

AXES = ("+Z", "+Y", "-Z")
HEIGHTS = (1.50, 1.70, 1.90)


def _drop_declared_axis(folder: Path) -> None:
    from mocap_ingest.manifest import read_manifest, write_manifest

    m = read_manifest(folder)
    write_manifest(dataclasses.replace(m, up_axis=None), folder, overwrite=True)


def make(data: Path) -> None:
    import torch

    from mocap_ingest.c3d_read import read_trial
    from mocap_ingest.c3d_write import write_c3d
    from simulate import simulate_session
    from simulate.library import gymnastics as G

    torch.set_num_threads(1)
    moves = [G.multi_somersault(2, pit_s=1.0), G.multi_somersault(3, pit_s=1.5),
             G.multi_somersault(2, back=False, pit_s=2.0), G.floor_roll(2)]
    for i, axis in enumerate(AXES):
        for seed in (1, 2):
            sim = simulate_session(data / f"gym{axis}-{seed}", "gymnastics", athletes=1, trials=4, seed=seed + 10 * i,
                                   marker_set="cmu-41", moves=moves, up_axis=axis, overwrite=True)
            _drop_declared_axis(sim.session_dirs[0])
            sim = simulate_session(data / f"dive{axis}-{seed}", "diving", athletes=1, trials=3, seed=seed + 10 * i,
                                   marker_set="cmu-41", static=False, up_axis=axis, overwrite=True)
            _drop_declared_axis(sim.session_dirs[0])
    sim = simulate_session(data / "people", "gymnastics", athletes=3, trials=1, seed=3, heights=HEIGHTS,
                           marker_set="plug-in-gait-39", overwrite=True)
    raw = data / "raw"
    raw.mkdir(parents=True, exist_ok=True)
    for t in sim.trials:  # loose, unprefixed, names that say nothing about the person
        person = "abc"[int(t.athlete[-2:]) - 1]
        tr = read_trial(t.c3d)
        write_c3d(raw / f"{'static' if t.kind == 'static' else 'tumble'}-{person}.c3d", tr.markers, tr.labels,
                  tr.rate_hz, events=tr.events, up_axis="+Z", is_static=t.kind == "static")
    (data / "made").write_text("ok\n")


def up_axes(data: Path) -> list[list[str]]:
    from mocap_ingest.ingest import ingest_paths
    from mocap_ingest.store import Store

    rows = []
    for kind in ("gym", "dive"):
        for axis in AXES:
            wrong = total = 0
            seen: dict[str, int] = {}
            for seed in (1, 2):
                folder = next((data / f"{kind}{axis}-{seed}").glob("*-Athlete01"))
                store_dir = Path(tempfile.mkdtemp(prefix="sf-store-"))
                with Store.open(store_dir) as st:
                    ingest_paths([folder], st)
                    for t in st.trials():
                        got = t.summary["details"]["up_axis_found"]
                        total += 1
                        wrong += got != axis
                        seen[got] = seen.get(got, 0) + 1
                shutil.rmtree(store_dir, ignore_errors=True)
            what = ("static + 2/3-turn somersaults into a pit + floor roll" if kind == "gym"
                    else "3 dives, no static")
            rows.append([f"{kind} {what}", axis, str(total), str(wrong),
                         ", ".join(f"{k} x{n}" for k, n in sorted(seen.items()))])
    return rows


def bodies(data: Path) -> tuple[list[list[str]], float]:
    from fit import fit_store
    from mocap_ingest.ingest import ingest_paths
    from mocap_ingest.store import Store

    store_dir = Path(tempfile.mkdtemp(prefix="sf-bodies-"))
    with Store.open(store_dir) as st:
        ingest_paths([data / "raw"], st)
    t0 = time.perf_counter()
    outcomes = fit_store(store_dir, "raw")
    seconds = time.perf_counter() - t0
    rows = []
    for o in outcomes:
        group = getattr(o, "calibration_group", None) or o.summary.get("calibration_group")
        rows.append([o.trial_id, f"{o.summary['residual_median_mm']:.1f}", f"{o.summary['residual_p95_mm']:.1f}",
                     f"{o.summary.get('height_m', float('nan')):.2f}",
                     str(len(group)) if group else "all 6 (pooled)"])
    for note in dict.fromkeys(n for o in outcomes for n in getattr(o, "notes", ())):
        print("note:", note)
    shutil.rmtree(store_dir, ignore_errors=True)
    return rows, seconds


def mismatch(data: Path) -> list[list[str]]:
    """Rigid-pair mismatch (fit.bodies) between trials of one person and of different people: simulated
    athletes of three sports (drawn heights) and the shared pycgm static/movement pair of one real person."""
    import itertools

    import torch

    from mocap_ingest.c3d_read import read_trial
    from fit.bodies import body_mismatch, rigid_distances
    from simulate import FaultConfig, simulate_session

    torch.set_num_threads(1)
    rows = []
    for sport, ms in (("gymnastics", "plug-in-gait-39"), ("diving", "cmu-41"), ("boxing", "plug-in-gait-39")):
        out = data / f"mismatch-{sport}"
        if (out / "simulation.json").is_file():
            from simulate import load_truth

            trials = sorted(out.glob("*/*.c3d"))
            who = [load_truth(p.with_suffix(".truth.npz")).athlete for p in trials]
        else:
            sim = simulate_session(out, sport, athletes=4, trials=2, seed=5, faults=FaultConfig(), marker_set=ms)
            trials, who = [t.c3d for t in sim.trials], [t.athlete for t in sim.trials]
        ds = [rigid_distances(tr.markers, tr.labels, tr.missing) for tr in (read_trial(p) for p in trials)]
        same, diff = [], []
        for (a, da), (b, db) in itertools.combinations(zip(who, ds), 2):
            (same if a == b else diff).append(body_mismatch(da, db)[0])
        rows.append([f"sim {sport} 4 athletes x 3 trials", f"{100 * max(same):.1f}", f"{100 * min(diff):.1f}",
                     f"{100 * float(np.median(diff)):.1f}"])
    shared = REPO.parent / "shared" / "data" / "c3d" / "pycgm"
    if shared.is_dir():
        a, b = (read_trial(shared / f) for f in ("Static_trial.c3d", "Movement_trial.c3d"))
        m = body_mismatch(rigid_distances(a.markers, a.labels, a.missing), rigid_distances(b.markers, b.labels, b.missing))
        rows.append(["real pycgm static vs movement (one person)", f"{100 * m[0]:.1f}", "-", "-"])
    return rows


def _table(rows, head) -> str:
    w = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    out = ["| " + " | ".join(h.ljust(w[i]) for i, h in enumerate(head)) + " |", "|" + "|".join("-" * (x + 2) for x in w) + "|"]
    out += ["| " + " | ".join(r[i].ljust(w[i]) for i in range(len(head))) + " |" for r in rows]
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="folder for the simulated sessions (made once)")
    ap.add_argument("--make-only", action="store_true", help="simulate the data and stop")
    ap.add_argument("--skip-fit", action="store_true")
    args = ap.parse_args()
    import logging

    logging.basicConfig(level=logging.WARNING)
    import mocap_ingest

    print(f"sportscap from {Path(mocap_ingest.__file__).parent.parent}")
    if not (args.data / "made").is_file():
        make(args.data)
    if args.make_only:
        return
    print(_table(up_axes(args.data), ["sessions (2 per row, cmu-41)", "lab up", "trials", "wrong frame",
                                      "stored up axes"]))
    print("\nrigid marker pair mismatch (median relative difference, %; fit.bodies.TOLERANCE = 3 %)")
    print(_table(mismatch(args.data), ["trials", "same person max", "different people min", "different median"]))
    if not args.skip_fit:
        rows, seconds = bodies(args.data)
        print(f"\nthree people {', '.join(f'{h:.2f}' for h in HEIGHTS)} m, loose and unprefixed in raw/ "
              f"(fit {seconds:.0f} s)")
        print(_table(rows, ["trial", "residual median mm", "residual p95 mm", "fitted height m",
                            "trials in its calibration"]))


if __name__ == "__main__":
    main()
