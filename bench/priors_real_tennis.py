"""Per-phase vs general embedding spaces on real fits: five tennis serves of one athlete, leave one serve out.

    python bench/priors_real_tennis.py [--c3d FILE] [--stance-s 0.6] [--out DIR]

The only real recording in ../shared/data/c3d with repeated multi-phase sport moves is
`kineticstoolkit/kinematics_tennis_serve.c3d` (OptiTrack, Plug-in Gait 39 markers, 50 Hz, 1,092 frames, one
athlete "Derrick", five serves). Its sibling `kinematics_tennis_serve_2players.c3d` is no second athlete: its
"Viktor" trajectories are Derrick's, 200 frames earlier and moved in space (the heights match to the bit), so
there is no held-out athlete; the evaluation holds out serves instead (`--split-by trial`).

Steps: read the C3D and fit it (`fit.fit_trials`, default config); label the serve phases from
the markers by the rule below (what an annotator would mark by eye; the frames are printed, and `--out`
writes them as the trial's annotation file); cut each serve into its own trial (frames stance start ..
landing; the walk back to the baseline between serves is no serve phase and is left out); then five builds
(`priors.build.build_prior`, taxonomy `tennis`, smpl_body, variance 0.95), each holding out one serve, and
print per phase the K its own space needs for the general space's held-out error at the general K.

Phase rule (heights are the Y-up marker heights; the hitting hand is the one whose FIN marker goes highest):
- contact:    each local maximum of the hitting hand's FIN marker above 1.7 m;
- toss:       from the last frame, in the 2 s before contact, at which the other hand's FIN marker is below
              its stance height + 0.1 m (the toss arm leaves the stance) to the deepest knee bend (lowest mean
              of LASI/RASI between toss start and contact), exclusive;
- swing:      the deepest knee bend .. contact (leg drive, racket drop, acceleration);
- follow-through: after contact .. the lowest pelvis within 0.5 s after contact (the landing absorbed);
- stance:     the `--stance-s` seconds before the toss (ready position, weight shift).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
DEFAULT_C3D = REPO.parent / "shared" / "data" / "c3d" / "kineticstoolkit" / "kinematics_tennis_serve.c3d"
PHASES = ("stance", "toss", "swing", "follow-through")


def serve_phases(trial, stance_s: float) -> list[dict[str, tuple[int, int]]]:
    """Per serve: {phase: (first frame, last frame)} in trial frames, by the rule in the module docstring."""
    col = {lab.split(":")[-1]: i for i, lab in enumerate(trial.labels)}
    for need in ("LFIN", "RFIN", "LASI", "RASI"):
        if need not in col:
            raise SystemExit(f"{trial.source}: marker {need} missing; the phase rule needs LFIN, RFIN, LASI, RASI")
    height = trial.markers[..., 1]  # (T, M) metres, Y-up
    right_hits = np.nanmax(height[:, col["RFIN"]]) >= np.nanmax(height[:, col["LFIN"]])
    hit, toss = (height[:, col["RFIN"]], height[:, col["LFIN"]]) if right_hits else \
        (height[:, col["LFIN"]], height[:, col["RFIN"]])
    pelvis = 0.5 * (height[:, col["LASI"]] + height[:, col["RASI"]])
    rate = float(trial.rate_hz)
    T = len(hit)
    inner = np.arange(1, T - 1)
    contacts = inner[(hit[inner] > 1.7) & (hit[inner] >= hit[inner - 1]) & (hit[inner] >= hit[inner + 1])]
    stance_n, before, after = int(round(stance_s * rate)), int(round(2.0 * rate)), int(round(0.5 * rate))
    serves = []
    for p in contacts:
        lo = max(0, p - before)
        if p - lo < before or p + after >= T:
            continue  # a serve cut by the trial's start or end
        base = np.nanmedian(toss[lo:lo + before // 3])
        below = np.flatnonzero(toss[lo:p] < base + 0.1)
        if not len(below):
            continue
        t0 = lo + int(below[-1]) + 1
        t1 = t0 + int(np.nanargmin(pelvis[t0:p]))
        land = p + 1 + int(np.nanargmin(pelvis[p + 1:p + 1 + after]))
        if t0 - stance_n < 0 or not t0 < t1 < p:
            continue
        t0, t1, p, land = int(t0), int(t1), int(p), int(land)
        serves.append({"stance": (t0 - stance_n, t0 - 1), "toss": (t0, t1 - 1), "swing": (t1, p),
                       "follow-through": (p + 1, land)})
    return serves


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--c3d", type=Path, default=DEFAULT_C3D)
    ap.add_argument("--stance-s", type=float, default=0.6, help="seconds of ready stance before the toss")
    ap.add_argument("--out", type=Path, default=None, help="write the phase annotation (JSON) and the prior here")
    args = ap.parse_args(argv)

    import logging

    logging.basicConfig(level=logging.WARNING)
    import body
    from mocap_ingest.c3d_read import read_trial
    from fit import fit_trials
    from priors.artifact import write_artifact
    from priors.build import BuildConfig, build_prior
    from priors.evaluate import format_evaluation
    from mocap_ingest.annotation import Interval
    from priors.sources import sequence_from_fit
    from priors.taxonomy import GENERAL, load_taxonomy

    if not args.c3d.is_file():
        print(f"{args.c3d}: no such file (the bench reads ../shared/data/c3d)", file=sys.stderr)
        return 2
    timings = {}
    t = time.perf_counter()
    trial = read_trial(args.c3d)
    model = body.load_body_arrays("default")
    (fit,) = fit_trials(model, [trial])
    timings["fit"] = time.perf_counter() - t
    res = fit.marker_residual_mm[np.isfinite(fit.marker_residual_mm)]
    print(f"{args.c3d.name}: {trial.num_frames} frames at {trial.rate_hz:g} Hz, {len(trial.labels)} markers, "
          f"subject {trial.subject or '-'}; fit residual median {np.median(res):.1f} mm, p95 "
          f"{np.percentile(res, 95):.1f} mm, {int((~fit.frame_valid).sum())} frames without fit "
          f"({timings['fit']:.1f} s)")

    serves = serve_phases(trial, args.stance_s)
    if len(serves) < 3:
        print(f"{args.c3d}: found {len(serves)} complete serves; leave-one-out needs at least 3", file=sys.stderr)
        return 1
    print(f"\n{len(serves)} serves; phase frames (first..last, trial frames):")
    print(f"{'serve':>6} " + " ".join(f"{m:>16}" for m in PHASES))
    for i, s in enumerate(serves):
        print(f"{i + 1:>6} " + " ".join(f"{f'{a}..{b} ({b - a + 1})':>16}" for a, b in (s[m] for m in PHASES)))

    athlete = trial.subject or "athlete"
    seqs = []
    for i, s in enumerate(serves):
        first, last = s["stance"][0], s["follow-through"][1]
        iv = tuple(Interval(a - first, b - first, m) for m, (a, b) in s.items())
        seqs.append(sequence_from_fit(fit, athlete=athlete, trial_id=f"serve{i + 1}", session_id=args.c3d.stem,
                                      frames=slice(first, last + 1), intervals=iv))
    tax = load_taxonomy("tennis")
    arrays = body.load_body_arrays("default")

    t = time.perf_counter()
    folds = []
    for s in seqs:
        cfg = BuildConfig(name="tennis-serve", version="0.0.1", split_by="trial", held_out=(s.trial_id,))
        folds.append(build_prior(seqs, tax, cfg, arrays).artifact.evaluation)
    published = build_prior(seqs, tax, BuildConfig(name="tennis-serve", version="1.0.0", split_by="trial"), arrays)
    timings["builds"] = time.perf_counter() - t

    print(f"\nprior from all {len(seqs)} serves ({sum(q.num_frames for q in seqs)} frames), K at 95 % variance: "
          + ", ".join(f"{m} {sp.num_components}" for m, sp in published.artifact.spaces.items()))
    print("\nheld-out serve 1, the build's own table:")
    print(format_evaluation(folds[0], max_rows=8))

    print("\nleave one serve out: K own space / general K for the general space's error at its K (error, deg)")
    print(f"{'held out':>9} " + " ".join(f"{m:>22}" for m in PHASES))
    verdicts = {"fewer": 0, "equal": 0, "more": 0}
    for ev in folds:
        cells = []
        for m in PHASES:
            sm = ev["summary"][m]
            kb, kg = sm["k_bin_for_same_error"], sm["k_general"]
            v = "fewer" if kb is not None and kb < kg else "equal" if kb == kg else "more"
            verdicts[v] += 1
            cells.append(f"{kb} / {kg} ({sm['general_error_at_k_general']:.2f})")
        print(f"{ev['held_out'][0]:>9} " + " ".join(f"{c:>22}" for c in cells))
    n = sum(verdicts.values())
    print(f"own space needs fewer components in {verdicts['fewer']} of {n} (serve, phase) cases, as many in "
          f"{verdicts['equal']}, more in {verdicts['more']}")

    ks = folds[0]["k"]
    show = [k for k in ks if k <= 10]
    print("\nmean over the folds, held-out error in deg at equal K (own space / general space):")
    print(f"{'K':>4} " + " ".join(f"{m:>20}" for m in PHASES))
    for k in show:
        i = ks.index(k)
        cells = [f"{np.mean([ev['per_bin_vs_general'][m]['bin'][i] for ev in folds]):6.2f} / "
                 f"{np.mean([ev['per_bin_vs_general'][m]['general'][i] for ev in folds]):6.2f}" for m in PHASES]
        print(f"{k:>4} " + " ".join(f"{c:>20}" for c in cells))
    gen_k = published.artifact.spaces[GENERAL].num_components
    print(f"(general space K at 95 % variance: {gen_k})")

    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        from core.atomic import atomic_write_text

        rows = [{"start": a, "end": b, "label": m} for s in serves for m, (a, b) in s.items()]
        ann = args.out / f"{args.c3d.stem}.labels.json"
        atomic_write_text(ann, json.dumps(rows, indent=1) + "\n")
        art = write_artifact(published.artifact, args.out / "tennis-serve@1.0.0.h5")
        print(f"\nwrote {ann} and {args.out / 'tennis-serve@1.0.0.h5'} ({art.content_digest[:19]}...)")
    print("\ntimings (s): " + ", ".join(f"{k} {v:.1f}" for k, v in timings.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
