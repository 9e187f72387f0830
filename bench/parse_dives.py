"""Action parsing on simulated dives (SportsCap Tab. 6 on our data): Top-1 per attribute and for the dive number
on held-out simulated athletes, the stream / head ablation with epochs to converge, time per training step,
Top-1 under capture faults and without translation (as `sportscap infer` output), and on a data set made through
the real pipeline (`sportscap parse simulate --through-fit --with-truth`: simulate -> C3D -> ingest -> fit).

    python bench/parse_dives.py [--train-athletes 6] [--test-athletes 3] [--epochs 15] [--seeds 0 1] [--jobs 2]
                                [--prior ../shared/data/smes/diving_smpl_pose_pca.json] [--cache DIR]
                                [--configs J:samb J+B:samb J+B+P:samb J+B+P:blackbox] [--fit-data FIT.npz]
                                [--models DIR]
    python bench/parse_dives.py --rescore DIR --fit-data FIT.npz      # the kept models on a through-fit set

Data: every feasible dive of `simulate.dives.feasible_dives` (101 dive numbers, all six groups) once per athlete;
train and test athletes are disjoint draws (seed s and 100 + s). Alpha: the body poses projected onto the prior
(default: the released SMES diving space, 25 components, one space). Epochs to converge: the first epoch whose
held-out dive-number Top-1 is within 95 % of that run's best. One worker process per seed (`--jobs`), torch on one
thread each. Faults (joint level, `simulate.dives.degrade`): gaps = spans of invalid frames filled by
interpolation; swaps = spans where left and right limbs trade places. "no translation (infer)": the test dives
with the pelvis trajectory dropped, as `parsing.features.read_motion` hands over `sportscap infer`'s smpl.npz (zero
trans: a weak-perspective camera has no metric translation), so the pelvis stays at the origin.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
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


def _features(trials, schema, rng=None, gap=0.0, swap=0.0, no_trans=False):
    from parsing.data import ParseData
    from parsing.features import motion_features
    from simulate.dives import degrade, dive_motion

    items = []
    for t in trials:
        m = dive_motion(t)
        if gap or swap:
            m = degrade(m, rng, gap_rate=gap, swap_rate=swap)
        if no_trans:       # `sportscap infer` writes zero translation (a weak-perspective camera has no metric one)
            m = dataclasses.replace(m, trans=None)
        items.append((motion_features(m), t.attrs, t.athlete, "direct"))
    return ParseData.build(schema, items)


def _converged(history) -> int:
    vals = [h["val_top1"] for h in history]
    best = max(vals)
    return next(i + 1 for i, v in enumerate(vals) if v >= 0.95 * best)


INFER = "no translation (infer)"


def _data_paths(cache: Path, seed: int, a: dict) -> dict[str, Path]:
    tag = f"seed{seed}-{a['train_athletes']}x{a['test_athletes']}"
    names = ["train", "test"] + [n for n, g, s in FAULTS if g or s] + [INFER]
    return {n: cache / f"{tag}-{n.replace(' ', '_').replace('%', 'pc').replace('(', '').replace(')', '')}.npz"
            for n in names}


def prepare_data(args_json: str) -> dict[str, str]:
    """Build (or find in the cache) one seed's data sets: train, test, the faulted test sets and the test set as
    `sportscap infer` would hand it over (no metric translation). Returns name -> file."""
    from body.kinematics import BodyShape
    from body.loaders import load_body_arrays
    from parsing.data import write_data
    from parsing.schema import load_schema
    from simulate.dives import feasible_dives, sample_dives

    a = json.loads(args_json)
    seed = a["seed"]
    paths = _data_paths(Path(a["cache"]), seed, a)
    if all(p.is_file() for p in paths.values()):
        return {k: str(v) for k, v in paths.items()}
    schema = load_schema("diving")
    dives = feasible_dives(schema)
    shape = BodyShape.from_model(load_body_arrays("default"))
    train_trials = sample_dives(a["train_athletes"], dives, shape, seed, first_athlete=0)
    test_trials = sample_dives(a["test_athletes"], dives, shape, 100 + seed, first_athlete=50)
    write_data(paths["train"], _features(train_trials, schema))
    write_data(paths["test"], _features(test_trials, schema))
    rng = np.random.default_rng(1000 + seed)
    for name, g, s in FAULTS:
        if g or s:
            write_data(paths[name], _features(test_trials, schema, rng, g, s))
    write_data(paths[INFER], _features(test_trials, schema, no_trans=True))
    return {k: str(v) for k, v in paths.items()}


def _config(text: str) -> tuple[str, str, str]:
    """'streams:head[:samb_input]'."""
    parts = text.split(":")
    from parsing.model import ModelConfig

    return parts[0], parts[1], parts[2] if len(parts) > 2 else ModelConfig.samb_input


def _key(streams: str, head: str, samb_input: str) -> str:
    from parsing.model import ModelConfig

    return f"{streams} {head}" + (f" ({samb_input})" if head == "samb" and samb_input != ModelConfig.samb_input else "")


def worker(args_json: str) -> dict:
    import torch

    torch.set_num_threads(1)
    import priors
    from parsing.data import read_data
    from parsing.model import ModelConfig
    from parsing.training import TrainConfig, evaluate, save_parser, train_parser

    a = json.loads(args_json)
    seed = a["seed"]
    files = a["data"]
    t0 = time.perf_counter()
    train, test = read_data(files["train"]), read_data(files["test"])
    faulted = {name: read_data(p) for name, p in files.items() if name not in ("train", "test")}
    data_s = time.perf_counter() - t0
    space = priors.load(a["prior"])
    out = {"seed": seed, "labels": len(set(train.label.tolist())), "train": len(train), "test": len(test),
           "data_seconds": data_s, "runs": {}}
    extra = {k: read_data(p) for k, p in a.get("extra", {}).items()}   # e.g. the through-fit test set
    for streams, head, samb_input in a["configs"]:
        t1 = time.perf_counter()
        res = train_parser(train, space if "P" in streams else None,
                           ModelConfig(streams=streams, head=head, samb_input=samb_input),
                           TrainConfig(epochs=a["epochs"], seed=seed, lr=a["lr"]), val=test, prior_spec=a["prior"],
                           progress=lambda h, k=_key(streams, head, samb_input): print(
                               f"[seed {seed}] {k} epoch {h['epoch']}: held-out {h['val_top1']:.3f}, "
                               f"{h['seconds']:.0f} s", flush=True))
        sp = space if "P" in streams else None
        row = {"test": evaluate(res.bundle, test, sp), "step_ms": res.step_seconds * 1000,
               "epochs_to_converge": _converged(res.history), "history": res.history,
               "train_seconds": time.perf_counter() - t1,
               "faults": {name: evaluate(res.bundle, d, sp)["label"] for name, d in faulted.items()},
               "extra": {}, "load_end": os.getloadavg()}
        for name, d in extra.items():      # per source (fit / truth) rows of the extra data sets
            for src, r in by_source(res.bundle, d, sp).items():
                row["extra"][f"{name} {src}"] = r
        key = _key(streams, head, samb_input)
        out["runs"][key] = row
        if a.get("models"):
            save_parser(Path(a["models"]) / f"seed{seed}-{streams}-{head}-{samb_input}", res)
        print(f"[seed {seed}] {key}: dive Top-1 {row['test']['label']:.3f} (from attributes "
              f"{row['test'].get('label_from_attrs', float('nan')):.3f}), converged at epoch "
              f"{row['epochs_to_converge']}, {row['step_ms']:.0f} ms/step, {row['train_seconds']:.0f} s, load "
              f"{row['load_end'][0]:.1f}", flush=True)
    return out


def by_source(bundle, data, space) -> dict:
    """{row source (fit / truth): the scores of `bundle` on those rows}, sources in sorted order."""
    from parsing.training import evaluate

    return {src: evaluate(bundle, data.subset(data.source == src), space) for src in sorted(set(data.source.tolist()))}


def rescore(models: Path, fit_data: Path, prior: str) -> None:
    """Score models kept by an earlier run (`--models`) on a through-fit data set, per row source."""
    import priors
    from parsing.data import read_data
    from parsing.training import load_parser

    d = read_data(fit_data)
    space = priors.load(prior)
    cols = ATTRS + ("label", "label_from_attrs")
    srcs = sorted(set(d.source.tolist()))
    print(f"{fit_data}: " + ", ".join(f"{int(np.sum(d.source == s))} rows {s}" for s in srcs)
          + f" ({len(set(d.athlete.tolist()))} athletes); load average {os.getloadavg()}")
    print(f"{'model':34s} {'rows':6s} " + " ".join(f"{c[:12]:>12s}" for c in cols))
    for folder in sorted(p for p in models.iterdir() if (p / "parser.pt").is_file()):
        b = load_parser(folder)
        for src, r in by_source(b, d, space if b.prior else None).items():
            print(f"{folder.name:34s} {src:6s} " + " ".join(f"{r[c]:12.3f}" if c in r else f"{'-':>12s}" for c in cols))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train-athletes", type=int, default=6)
    ap.add_argument("--test-athletes", type=int, default=3)
    ap.add_argument("--epochs", type=int, default=15)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--prior", default=str(Path(__file__).resolve().parents[2] / "shared/data/smes/diving_smpl_pose_pca.json"))
    ap.add_argument("--configs", nargs="+", default=[f"{s}:{h}" for s, h in CONFIGS],
                    help="streams:head[:samb_input] to train (default: the four of the ablation)")
    ap.add_argument("--cache", type=Path, default=None,
                    help="folder for the simulated data sets (reused when present; default: a fresh temp folder)")
    ap.add_argument("--fit-data", type=Path, default=None,
                    help="a data set from 'sportscap parse simulate --through-fit --with-truth': every model is "
                         "also scored on its fitted rows and on the same dives' true poses")
    ap.add_argument("--models", type=Path, default=None, help="keep the trained models here (default: a temp folder)")
    ap.add_argument("--rescore", type=Path, default=None,
                    help="train nothing: score the models kept in this folder (--models of a run) on --fit-data")
    ap.add_argument("--json", type=Path, default=None, help="also write every figure here")
    args = ap.parse_args()
    if args.rescore:
        if not args.fit_data:
            ap.error("--rescore needs --fit-data")
        return rescore(args.rescore, args.fit_data, args.prior)
    t_start = time.perf_counter()
    print(f"load average at start: {os.getloadavg()}", flush=True)
    from concurrent.futures import ProcessPoolExecutor

    models = args.models or Path(tempfile.mkdtemp(prefix="parse-bench-"))
    models.mkdir(parents=True, exist_ok=True)
    cache = args.cache or models / "data"
    cache.mkdir(parents=True, exist_ok=True)
    configs = [_config(c) for c in args.configs]
    base = {"train_athletes": args.train_athletes, "test_athletes": args.test_athletes, "cache": str(cache)}
    t_data = time.perf_counter()
    with ProcessPoolExecutor(max_workers=min(args.jobs, len(args.seeds))) as ex:
        files = dict(zip(args.seeds, ex.map(prepare_data, [json.dumps(base | {"seed": s}) for s in args.seeds])))
    print(f"data sets ready in {time.perf_counter() - t_data:.0f} s ({cache})", flush=True)
    extra = {"through fit": str(args.fit_data)} if args.fit_data else {}
    # one job per (seed, config): on a shared machine more, smaller processes finish sooner
    jobs = [json.dumps({"seed": s, "epochs": args.epochs, "lr": args.lr, "prior": args.prior, "models": str(models),
                        "configs": [c], "data": files[s], "extra": extra}) for s in args.seeds for c in configs]
    with ProcessPoolExecutor(max_workers=args.jobs) as ex:
        parts = list(ex.map(worker, jobs))
    results = []
    for s in args.seeds:       # merge each seed's runs
        mine = [p for p in parts if p["seed"] == s]
        results.append(mine[0] | {"runs": {k: v for p in mine for k, v in p["runs"].items()}})
    keys = [_key(*c) for c in configs]

    r0 = results[0]
    print(f"\ndata: {r0['train']} training dives ({args.train_athletes} athletes), {r0['test']} test dives "
          f"({args.test_athletes} held-out athletes), {r0['labels']} dive numbers; prior {args.prior}; "
          f"{args.epochs} epochs, lr {args.lr}")
    cols = ATTRS + ("label", "label_from_attrs")

    def cell(vals):
        return "-" if vals[0] is None else f"{np.mean(vals):.3f} ({'/'.join(f'{x:.2f}' for x in vals)})"

    print("\nTop-1 on held-out athletes, mean of seeds " + ", ".join(map(str, args.seeds)) + " (each seed in brackets)")
    print(f"{'model':28s} " + " ".join(f"{c[:12]:>17s}" for c in cols) + f" {'conv. epoch':>12s} {'ms/step':>8s}")
    for key in keys:
        cells = [cell([r["runs"][key]["test"].get(c) for r in results]) for c in cols]
        conv = "/".join(str(r["runs"][key]["epochs_to_converge"]) for r in results)
        ms = np.mean([r["runs"][key]["step_ms"] for r in results])
        print(f"{key:28s} " + " ".join(f"{c:>17s}" for c in cells) + f" {conv:>12s} {ms:8.0f}")
    names = [n for n, _, _ in FAULTS] + [INFER]
    print("\nDive-number Top-1 (task head) on the test athletes, models trained clean; mean of seeds")
    print(f"{'model':28s} " + " ".join(f"{n:>22s}" for n in names))
    for key in keys:
        vals = [np.mean([r["runs"][key]["test"]["label"] if n == "clean" else r["runs"][key]["faults"][n]
                         for r in results]) for n in names]
        print(f"{key:28s} " + " ".join(f"{v:22.3f}" for v in vals))
    if extra:
        sets = sorted(results[0]["runs"][keys[0]]["extra"])
        print(f"\nThrough the real pipeline ({args.fit_data}): Top-1 per row source, mean of seeds (each seed)")
        print(f"{'model':28s} {'set':22s} " + " ".join(f"{c[:12]:>17s}" for c in cols) + f" {'n':>5s}")
        n_rows = {}
        from parsing.data import read_data

        d = read_data(args.fit_data)
        for src in set(d.source.tolist()):
            n_rows[f"through fit {src}"] = int(np.sum(d.source == src))
        for key in keys:
            for name in sets:
                cells = [cell([r["runs"][key]["extra"][name].get(c) for r in results]) for c in cols]
                print(f"{key:28s} {name:22s} " + " ".join(f"{c:>17s}" for c in cells) + f" {n_rows.get(name, 0):5d}")
    print(f"\ntotal {time.perf_counter() - t_start:.0f} s; load average at end: {os.getloadavg()}")
    if args.json:
        args.json.write_text(json.dumps({"results": results, "args": {k: str(v) for k, v in vars(args).items()}},
                                        indent=1, default=float))


if __name__ == "__main__":
    main()
