"""Action parsing on simulated dives (SportsCap Tab. 6 on our data): Top-1 per attribute and for the dive number
on held-out simulated athletes, the stream / head ablation with epochs to converge, time per training step,
Top-1 under capture faults, and a subset of dives through the real pipeline (simulate -> C3D -> ingest -> fit).

    python bench/parse_dives.py [--train-athletes 6] [--test-athletes 3] [--epochs 15] [--seeds 0 1] [--jobs 2]
                                [--prior /work/shared/data/smes/diving_smpl_pose_pca.json] [--fit-dives 8]

Data: every feasible dive of `simulate.dives.feasible_dives` (101 dive numbers, all six groups) once per athlete;
train and test athletes are disjoint draws (seed s and 100 + s). Alpha: the body poses projected onto the prior
(default: the released SMES diving space, 25 components, one space). Epochs to converge: the first epoch whose
held-out dive-number Top-1 is within 95 % of that run's best. One worker process per seed (`--jobs`), torch on one
thread each. Faults (joint level, `simulate.dives.degrade`): gaps = spans of invalid frames filled by
interpolation; swaps = spans where left and right limbs trade places.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

CONFIGS = [("J", "samb"), ("J+B", "samb"), ("J+B+P", "samb"), ("J+B+P", "blackbox")]
FAULTS = [("clean", 0.0, 0.0), ("gaps 10%", 0.10, 0.0), ("gaps 30%", 0.30, 0.0), ("swaps 5%", 0.0, 0.05),
          ("swaps 15%", 0.0, 0.15), ("gaps 10% + swaps 5%", 0.10, 0.05)]
ATTRS = ("direction", "armstand", "somersaults", "twists", "position")


def _features(trials, schema, rng=None, gap=0.0, swap=0.0):
    from parsing.data import ParseData
    from parsing.features import motion_features
    from simulate.dives import degrade, dive_motion

    items = []
    for t in trials:
        m = dive_motion(t)
        if gap or swap:
            m = degrade(m, rng, gap_rate=gap, swap_rate=swap)
        items.append((motion_features(m), t.attrs, t.athlete, "direct"))
    return ParseData.build(schema, items)


def _converged(history) -> int:
    vals = [h["val_top1"] for h in history]
    best = max(vals)
    return next(i + 1 for i, v in enumerate(vals) if v >= 0.95 * best)


def worker(args_json: str) -> dict:
    import torch

    torch.set_num_threads(1)
    import priors
    from body.kinematics import BodyShape
    from body.loaders import load_body_arrays
    from parsing.model import ModelConfig
    from parsing.schema import load_schema
    from parsing.training import TrainConfig, evaluate, save_parser, train_parser
    from simulate.dives import feasible_dives, sample_dives

    a = json.loads(args_json)
    seed = a["seed"]
    schema = load_schema("diving")
    dives = feasible_dives(schema)
    shape = BodyShape.from_model(load_body_arrays("default"))
    t0 = time.perf_counter()
    train_trials = sample_dives(a["train_athletes"], dives, shape, seed, first_athlete=0)
    test_trials = sample_dives(a["test_athletes"], dives, shape, 100 + seed, first_athlete=50)
    train = _features(train_trials, schema)
    test = _features(test_trials, schema)
    data_s = time.perf_counter() - t0
    space = priors.load(a["prior"])
    out = {"seed": seed, "labels": len(set(train.label.tolist())), "train": len(train), "test": len(test), "data_seconds": data_s, "runs": {}}
    faulted = {name: _features(test_trials, schema, np.random.default_rng(1000 + seed), g, s)
               for name, g, s in FAULTS if g or s}
    for streams, head in a["configs"]:
        t1 = time.perf_counter()
        res = train_parser(train, space if "P" in streams else None, ModelConfig(streams=streams, head=head),
                           TrainConfig(epochs=a["epochs"], seed=seed, lr=a["lr"]), val=test,
                           prior_spec=a["prior"])
        sp = space if "P" in streams else None
        row = {"test": evaluate(res.bundle, test, sp), "step_ms": res.step_seconds * 1000,
               "epochs_to_converge": _converged(res.history), "history": res.history,
               "train_seconds": time.perf_counter() - t1,
               "faults": {name: evaluate(res.bundle, d, sp)["label"] for name, d in faulted.items()}}
        key = f"{streams} {head}"
        out["runs"][key] = row
        if a.get("models"):
            save_parser(Path(a["models"]) / f"seed{seed}-{streams}-{head}", res)
        print(f"[seed {seed}] {key}: dive Top-1 {row['test']['label']:.3f}, converged at epoch "
              f"{row['epochs_to_converge']}, {row['step_ms']:.0f} ms/step, {row['train_seconds']:.0f} s", flush=True)
    return out


def fit_subset(n_dives: int, seed: int, work: Path):
    """`n_dives` dives by one athlete through simulate -> C3D -> ingest (read_trial) -> calibrate + fit; returns
    (attrs, truth Motion, fit Motion) per dive and the fit's frames per second."""
    import dataclasses

    from body.kinematics import BodyShape
    from body.loaders import load_body_arrays
    from body.markers import resolve_layout
    from fit.config import FitConfig
    from fit.pipeline import calibrate_trials, fit_trial
    from fit.prior import default_pose_prior
    from mocap_ingest.c3d_read import read_trial
    from parsing.features import Motion
    from parsing.schema import load_schema
    from simulate import FaultConfig, simulate_session
    from simulate.dives import dive_move, feasible_dives

    schema = load_schema("diving")
    rng = np.random.default_rng(seed)
    dives = [feasible_dives(schema)[i] for i in rng.choice(len(feasible_dives(schema)), n_dives, replace=False)]
    moves = [dataclasses.replace(dive_move(d), name=schema.encode(d)) for d in dives]
    sim = simulate_session(work, "diving", athletes=1, trials=len(moves), seed=seed, moves=moves,
                           faults=FaultConfig(), marker_set="plug-in-gait-39")
    model = load_body_arrays("default")
    cfg = FitConfig()
    sts = list(sim.trials)
    trials = [read_trial(t.c3d, up_axis="+Z") for t in sts]   # the lab frame simulate_session writes (Z up)
    shape = BodyShape.from_model(model, cfg.num_betas)
    spec = resolve_layout(None, model, labels=trials[0].labels)
    prior = default_pose_prior(model.num_joints)
    calib = calibrate_trials(shape, trials, spec, prior, cfg, [t.kind == "static" for t in sts])
    by_name = {m.name: d for m, d in zip(moves, dives)}
    out, frames, secs = [], 0, 0.0
    for st, tr in zip(sts, trials):
        if st.kind == "static":
            continue
        d = by_name[st.move]
        t1 = time.perf_counter()
        f = fit_trial(shape, calib, tr, spec, prior, cfg)
        secs += time.perf_counter() - t1
        frames += f.num_frames
        truth = st.load_truth()
        T = len(truth.poses)
        out.append((d, Motion(truth.poses, truth.trans, truth.betas, np.ones(T, bool), truth.rate_hz, st.trial, "truth"),
                    Motion(f.poses, f.trans, f.betas, f.frame_valid, f.rate_hz, st.trial, "fit")))
    return out, frames / max(secs, 1e-9)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train-athletes", type=int, default=6)
    ap.add_argument("--test-athletes", type=int, default=3)
    ap.add_argument("--epochs", type=int, default=15)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--prior", default="/work/shared/data/smes/diving_smpl_pose_pca.json")
    ap.add_argument("--fit-dives", type=int, default=8)
    ap.add_argument("--configs", nargs="+", default=[f"{s}:{h}" for s, h in CONFIGS],
                    help="streams:head pairs to train (default: all four)")
    ap.add_argument("--json", type=Path, default=None, help="also write every figure here")
    args = ap.parse_args()
    t_start = time.perf_counter()
    print(f"load average at start: {open('/proc/loadavg').read().split()[:3]}", flush=True)
    from concurrent.futures import ProcessPoolExecutor

    models = Path(tempfile.mkdtemp(prefix="parse-bench-"))
    configs = [tuple(c.split(":")) for c in args.configs]
    # one job per (seed, config): on a shared machine more, smaller processes finish sooner
    jobs = [json.dumps({"seed": s, "train_athletes": args.train_athletes, "test_athletes": args.test_athletes,
                        "epochs": args.epochs, "lr": args.lr, "prior": args.prior, "models": str(models),
                        "configs": [c]}) for s in args.seeds for c in configs]
    with ProcessPoolExecutor(max_workers=args.jobs) as ex:
        futs = [ex.submit(worker, j) for j in jobs]
        fit_rows, fit_fps = [], 0.0
        if args.fit_dives:
            fit_rows, fit_fps = fit_subset(args.fit_dives, 7, models / "sim")
        parts = [f.result() for f in futs]
    results = []
    for s in args.seeds:       # merge each seed's runs
        mine = [p for p in parts if p["seed"] == s]
        results.append(mine[0] | {"runs": {k: v for p in mine for k, v in p["runs"].items()}})

    r0 = results[0]
    print(f"\ndata: {r0['train']} training dives ({args.train_athletes} athletes), {r0['test']} test dives "
          f"({args.test_athletes} held-out athletes), {r0['labels']} dive numbers; prior {args.prior}; "
          f"{args.epochs} epochs, lr {args.lr}")
    cols = ATTRS + ("label", "label_from_attrs")
    print("\nTop-1 on held-out athletes, mean of seeds " + ", ".join(map(str, args.seeds)) + " (each seed in brackets)")
    print(f"{'model':20s} " + " ".join(f"{c[:12]:>17s}" for c in cols) + f" {'conv. epoch':>12s} {'ms/step':>8s}")
    for streams, head in configs:
        key = f"{streams} {head}"
        cells = []
        for c in cols:
            v = [r["runs"][key]["test"].get(c) for r in results]
            cells.append("-" if v[0] is None else f"{np.mean(v):.3f} ({'/'.join(f'{x:.2f}' for x in v)})")
        conv = "/".join(str(r["runs"][key]["epochs_to_converge"]) for r in results)
        ms = np.mean([r["runs"][key]["step_ms"] for r in results])
        print(f"{key:20s} " + " ".join(f"{c:>17s}" for c in cells) + f" {conv:>12s} {ms:8.0f}")
    print("\nDive-number Top-1 (task head) under capture faults on the test athletes, mean of seeds")
    print(f"{'model':20s} " + " ".join(f"{n:>20s}" for n, _, _ in FAULTS))
    for streams, head in configs:
        key = f"{streams} {head}"
        vals = [np.mean([r["runs"][key]["test"]["label"] if n == "clean" else r["runs"][key]["faults"][n]
                         for r in results]) for n, _, _ in FAULTS]
        print(f"{key:20s} " + " ".join(f"{v:20.3f}" for v in vals))
    if fit_rows:
        from parsing.features import motion_features
        from parsing.schema import load_schema
        from parsing.training import load_parser, parse
        import priors

        schema = load_schema("diving")
        space = priors.load(args.prior)
        print(f"\nThrough the real pipeline ({len(fit_rows)} dives, 1 athlete, simulate -> C3D with default faults "
              f"-> read_trial -> calibrate + fit at {fit_fps:.0f} frames/s), seed {args.seeds[0]} models")
        print(f"{'model':20s} {'truth poses':>12s} {'fitted poses':>13s}")
        for streams, head in configs:
            b = load_parser(models / f"seed{args.seeds[0]}-{streams}-{head}")
            sp = space if "P" in streams else None
            ok_t = np.mean([parse(b, motion_features(t), sp).label == schema.encode(d) for d, t, _ in fit_rows])
            ok_f = np.mean([parse(b, motion_features(f), sp).label == schema.encode(d) for d, _, f in fit_rows])
            print(f"{streams + ' ' + head:20s} {ok_t:12.3f} {ok_f:13.3f}")
        print("dives: " + ", ".join(schema.encode(d) for d, _, _ in fit_rows))
    print(f"\ntotal {time.perf_counter() - t_start:.0f} s; load average at end: {open('/proc/loadavg').read().split()[:3]}")
    if args.json:
        args.json.write_text(json.dumps({"results": results}, indent=1, default=float))


if __name__ == "__main__":
    main()
