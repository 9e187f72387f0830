"""Per-sub-motion vs general embedding spaces through the real lab pipeline: simulate -> ingest -> fit -> build.

    python bench/priors_pipeline.py [--athletes 6] [--dives 5] [--seed 0] [--held-out 2] [--out DIR]
                                    [--source fits|truth|both] [--no-faults] [--independent-style]

Simulates a diving session (athletes x (static + dives)), ingests it into a temporary store, fits every session,
builds the prior (`priors.actions.build`, smpl_body, variance 0.95) with `--held-out` athletes held out
(the last ones by name; 0 = the build's default split), and prints the artifact's held-out table
(`priors.evaluate.format_evaluation`) plus, per sub-motion, the K its own space needs for the error the
general space reaches at the general K. `--source truth` builds the same prior from the simulator's ground-truth
poses (same labels, same split), which separates what the simulator puts into the data from what the fitter
adds; `both` prints both. `--independent-style` simulates the athletes' style as the simulator did before
it became coherent (every style term drawn independently per channel: `athletes.STYLE_INDEPENDENT = 1.0`,
which reproduces the old draws exactly), for before/after comparisons. Timings per stage at the end.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _summary_lines(evaluation: dict) -> list[str]:
    out = []
    from priors.evaluate import in_taxonomy_order

    for m in in_taxonomy_order(evaluation, evaluation.get("summary", {})):
        s = evaluation["summary"][m]
        k_bin = s["k_bin_for_same_error"]
        verdict = "fewer" if k_bin is not None and k_bin < s["k_general"] else \
            "equal" if k_bin == s["k_general"] else "MORE"
        out.append(f"  {m:>11}: own space K={k_bin} vs general K={s['k_general']} for "
                   f"{s['general_error_at_k_general']:.2f} {evaluation['units']}  ({verdict})")
    return out


def _truth_sequences(sim, rate_hz: float):
    """The simulator's ground-truth poses as PoseSequences, labelled from the same annotation intervals."""
    from simulate.session import load_truth
    from mocap_ingest.annotation import Interval
    from priors.sources import make_sequence

    seqs = []
    for t in sim.trials:
        if t.kind == "static":
            continue
        iv = tuple(Interval(int(a), int(b), str(lab)) for lab, a, b in t.submotions)
        seqs.append(make_sequence(load_truth(t.truth).poses, athlete=t.athlete, trial_id=t.trial, rate_hz=rate_hz,
                                  session_id=f"truth-{t.athlete}", intervals=iv))
    return seqs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--athletes", type=int, default=6)
    ap.add_argument("--dives", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--held-out", type=int, default=2, help="hold out the last N athletes (0: the build's default)")
    ap.add_argument("--source", choices=("fits", "truth", "both"), default="fits")
    ap.add_argument("--no-faults", action="store_true", help="simulate clean markers (no noise, gaps, swaps, ghosts)")
    ap.add_argument("--independent-style", action="store_true",
                    help="style noise independent per channel (the simulator before synergies), for comparison")
    ap.add_argument("--out", type=Path, default=None, help="keep the session, store and registry here")
    args = ap.parse_args(argv)

    import logging

    logging.basicConfig(level=logging.WARNING)
    import torch

    torch.set_num_threads(1)
    from fit import fit_store
    from mocap_ingest.ingest import ingest_paths
    from simulate.faults import FaultConfig
    from simulate.session import simulate_session
    from mocap_ingest.store import Store
    from priors.actions import build
    from priors.bins import BinningConfig, GateConfig
    from priors.build import BuildConfig, build_prior
    from priors.evaluate import format_evaluation
    from priors.taxonomy import load_taxonomy
    import body
    import simulate.athletes as sim_athletes

    if args.independent_style:  # read at call time by sample_athletes / trial_variation
        sim_athletes.STYLE_INDEPENDENT = 1.0

    tmp = None
    if args.out is None:
        tmp = tempfile.TemporaryDirectory(prefix="sportscap-priors-bench-")
        out = Path(tmp.name)
    else:
        out = args.out
        out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    names = [f"Athlete{i + 1:02d}" for i in range(args.athletes)]
    held = tuple(names[-args.held_out:]) if args.held_out > 0 else None
    print(f"diving: {args.athletes} athletes x (static + {args.dives} dives), seed {args.seed}, "
          f"held out: {', '.join(held) if held else 'default split'}; faults {'off' if args.no_faults else 'default'}; "
          f"style {'independent per channel' if args.independent_style else 'coherent (synergies)'}")

    t = time.perf_counter()
    sim = simulate_session(out / "session", sport="diving", athletes=args.athletes, trials=args.dives, seed=args.seed,
                           faults=FaultConfig.clean() if args.no_faults else None, overwrite=True)
    timings["simulate"] = time.perf_counter() - t
    print(f"simulated {len(sim.trials)} trials, {sim.num_frames} frames")
    evaluations = {}

    if args.source in ("fits", "both"):
        t = time.perf_counter()
        store_dir = out / "store"
        with Store.open(store_dir, create=True) as store:
            rep = ingest_paths(sim.session_dirs, store)
            session_ids = sorted({r.session_id for r in store.trials()})
        if not rep.ok:
            print(f"ingest failed: {rep.failed[0].error}", file=sys.stderr)
            return 1
        timings["ingest"] = time.perf_counter() - t
        t = time.perf_counter()
        outcomes = []
        for sid in session_ids:
            outcomes += fit_store(store_dir, sid)
        timings["fit"] = time.perf_counter() - t
        med = [o.summary.get("residual_median_mm") for o in outcomes if o.summary.get("residual_median_mm") is not None]
        print(f"fitted {len(outcomes)} trials, {sum(o.frames for o in outcomes)} frames, "
              f"mean residual median {sum(med) / max(len(med), 1):.2f} mm")
        t = time.perf_counter()
        built = build(sport="diving", name="bench", version="0.0.1", store=store_dir, registry=out / "registry",
                      held_out=held, out=out / "bench-fits.h5")
        timings["build (fits)"] = time.perf_counter() - t
        evaluations["fits"] = (built.artifact.evaluation, {m: s.num_components for m, s in built.artifact.spaces.items()})

    if args.source in ("truth", "both"):
        t = time.perf_counter()
        seqs = _truth_sequences(sim, 120.0)
        config = BuildConfig(name="bench-truth", version="0.0.1", held_out=held,
                             binning=BinningConfig(GateConfig()))
        res = build_prior(seqs, load_taxonomy("diving"), config, body.load_body_arrays("default"))
        timings["build (truth)"] = time.perf_counter() - t
        evaluations["truth"] = (res.artifact.evaluation, {m: s.num_components for m, s in res.artifact.spaces.items()})

    for src, (ev, ks) in evaluations.items():
        print(f"\n=== prior built from {'the fitted poses' if src == 'fits' else 'the ground-truth poses'} ===")
        print("published K (variance 0.95, all athletes): " + ", ".join(f"{m} {k}" for m, k in ks.items()))
        print(format_evaluation(ev))
        print("K own space for the general space's error at its K, vs the general K:")
        print("\n".join(_summary_lines(ev)))

    timings["total"] = sum(timings.values())
    print("\ntimings (s): " + ", ".join(f"{k} {v:.1f}" for k, v in timings.items()))
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
