"""Bench: what a lab-built sub-motion prior is worth to the monocular network, end to end, on held-out athletes.

The lab path as a lab runs it, through the library actions the CLI calls:

1. simulate: training athletes doing dives of the forward (1xx) and twisting (5xxx) groups, and held-out
   athletes doing those AND the back group (203C, a dive group no training athlete performs); the same for
   a second sport with another taxonomy (boxing: guard / punch / kick / dodge, in any order);
2. ingest the TRAINING athletes' sessions into a store (`mocap_ingest.ingest_paths`), fit them
   (`fit.fit_store`), `priors build` from that store (`priors.actions.build`: per-sub-motion spaces and the
   general space, published to a registry): the held-out athletes never reach the store;
3. film pairs (`trainer.synthetic.render_poses`, written and read through `pairs`' format): training images
   from the training athletes' FITS (what a lab pairs its video with) and their annotated sub-motions;
   test images from the held-out athletes' TRUE poses and true sub-motions; camera yaw all round, distance
   and height varied, cluttered backgrounds, a bar across a limb in a share of images, motion blur at the
   motion's own speed (sub-frames across the exposure where the root turns by more than `--blur-min-deg`),
   the athlete filmed at 64-128 px and resampled to `--size`;
4. train the motion embedding network (`trainer.train`) per Tab. 2 row and seed, and evaluate on the
   held-out athletes: PCK@0.3/0.5 (torso-normalized, per sub-motion), MPJPE, PA-MPJPE, sub-motion accuracy
   per class from single frames and from the sequence (`trainer.sequence`: the dive's sub-motion order;
   for boxing a window of neighbouring frames), the unseen dive group on its own, seconds per step, and the
   mean-pose baseline; then a learning curve over the number of labelled training images.

Sub-motion loss: class-balanced cross-entropy by default (`--class-weights balanced`, TrainConfig.class_weights):
the twist and entry are a few frames of each dive and plain cross-entropy (`--class-weights none`, the paper's)
never predicts them at CPU budgets.

Regime: 2D supervision (`--w-smpl 0`, default): SMART's images carry 2D keypoints and sub-motion labels,
the prior comes from separate mocap, which is the paper's setting for Tab. 2. `--w-smpl 2` adds the paper's
3D-parameter loss (images with mocap pose labels). Decoding for the PCK columns uses the predicted sub-motion
(the network's own choice, as at inference); "oracle" columns use the true label.

    python bench/prior_value.py --tiny                    # smoke size (tests/bench), well under a minute
    python bench/prior_value.py                           # the CPU default (docs/results.md gives the command run)
    python bench/prior_value.py --steps 600 --curve 250 1000 --curve-epochs 24 --curve-seeds 0 1   # same epochs per size
    python bench/prior_value.py --size 128 --width 64 --steps 3000 --curve 250 1000 4000 --depth resnet18 resnet50
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

FORWARD_AND_TWIST = ("forward_tuck_1.5", "forward_pike_2.5", "forward_twist", "forward_tuck_2.5")
ALL_DIVES = FORWARD_AND_TWIST + ("back_tuck_1.5",)
UNSEEN_GROUP = "2"
DIVE_ORDER = ("take-off", "somersault", "twist", "entry")   # every dive's sub-motions come in this order   # the back group: the first digit of 203C


def _dive_moves(names):
    from simulate.library import diving

    make = {"forward_tuck_1.5": lambda: diving.forward_tuck(1.5), "forward_pike_2.5": lambda: diving.forward_pike(2.5),
            "forward_twist": diving.forward_twist, "forward_tuck_2.5": lambda: diving.forward_tuck(2.5),
            "back_tuck_1.5": lambda: diving.back_tuck(1.5)}
    return [make[n]() for n in names]


def _group(move_name: str) -> str:
    """The dive group: the first digit of the FINA code that starts the move name ('203C back ...' -> '2')."""
    return move_name[:1] if move_name[:1].isdigit() else "-"


@dataclass
class Frames:
    """Frames to film: poses (N, S, 72) world, trans (N, S, 3), betas (N, B), labels (N,) into `names`,
    sequence (N,) trial index, time (N,) frame index, group (N,) dive group."""

    poses: np.ndarray
    trans: np.ndarray
    betas: np.ndarray
    labels: np.ndarray
    names: tuple[str, ...]
    sequence: np.ndarray
    time: np.ndarray
    group: np.ndarray
    blurred: int = 0   # images with motion-blur sub-frames

    def take(self, idx) -> "Frames":
        return Frames(self.poses[idx], self.trans[idx], self.betas[idx], self.labels[idx], self.names,
                      self.sequence[idx], self.time[idx], self.group[idx], self.blurred)


def _subframes(poses: np.ndarray, trans: np.ndarray, valid: np.ndarray, frames: np.ndarray, rate_hz: float,
               exposure: float, blur_min_deg: float):
    """(K, 3, 72), (K, 3, 3) sub-frames at -exposure/2, 0, +exposure/2 (nearest mocap frames) for `frames`;
    the middle pose is repeated where the root turns by less than `blur_min_deg` over the exposure (no
    visible blur, no extra render) or a neighbour is invalid."""
    from scipy.spatial.transform import Rotation

    T = len(poses)
    h = max(1, int(round(0.5 * exposure * rate_hz)))
    lo, hi = np.clip(frames - h, 0, T - 1), np.clip(frames + h, 0, T - 1)
    root = np.nan_to_num(poses[:, :3])   # invalid fit frames are NaN; they get no blur (valid below)
    turn = np.degrees((Rotation.from_rotvec(root[lo]).inv() * Rotation.from_rotvec(root[hi])).magnitude())
    blur = (turn >= blur_min_deg) & valid[lo] & valid[hi]
    lo, hi = np.where(blur, lo, frames), np.where(blur, hi, frames)
    P = np.stack([poses[lo], poses[frames], poses[hi]], 1).reshape(len(frames), 3, 72)
    Tr = np.stack([trans[lo], trans[frames], trans[hi]], 1)
    return P, Tr, blur


def _collect(trials, names, n_max: int, rng, exposure: float, blur_min_deg: float, contiguous: bool) -> Frames:
    """trials: [(poses (T,24,3), trans (T,3), betas (B,), valid (T,), labels (T,) into names, rate, move)].
    contiguous: every k-th frame of every trial (sequences for the order decode); else a random sample."""
    usable = [np.flatnonzero(tr[3] & (tr[4] >= 0)) for tr in trials]
    total = sum(len(u) for u in usable)
    if contiguous:
        step = max(1, int(np.ceil(total / max(n_max, 1))))
        chosen = [u[::step] for u in usable]
    else:
        rows = np.concatenate([np.stack([np.full(len(u), i), u], 1) for i, u in enumerate(usable)])
        sel = rows[np.sort(rng.permutation(len(rows))[:n_max])]
        chosen = [sel[sel[:, 0] == i, 1] for i in range(len(trials))]
    P, Tr, B, L, Sq, Tm, G = [], [], [], [], [], [], []
    nblur = 0
    for i, tr in enumerate(trials):
        fr = np.asarray(chosen[i], np.int64)
        if fr.size == 0:
            continue
        poses, trans, betas, valid, labels, rate, move = tr
        p, t, blur = _subframes(poses.reshape(len(poses), 72), trans, valid, fr, rate, exposure, blur_min_deg)
        nblur += int(blur.sum())
        P.append(p), Tr.append(t), B.append(np.tile(betas, (len(fr), 1))), L.append(labels[fr])
        Sq.append(np.full(len(fr), i)), Tm.append(fr), G.append(np.full(len(fr), _group(move), dtype=object))
    f = Frames(np.concatenate(P), np.concatenate(Tr), np.concatenate(B), np.concatenate(L), tuple(names),
               np.concatenate(Sq), np.concatenate(Tm), np.concatenate(G), nblur)
    return f


def _relabel(labels: np.ndarray, names, classes) -> np.ndarray:
    lut = np.array([list(classes).index(n) if n in classes else -1 for n in names] + [-1], np.int64)
    return lut[np.asarray(labels, np.int64)]


def lab_path(sport: str, work: Path, args, log) -> dict:
    """Simulate, ingest + fit + build from the training athletes; collect training (fit) and test (truth) frames."""
    from fit import fit_store
    from fit.fit_io import read_fit
    from mocap_ingest.ingest import ingest_paths
    from mocap_ingest.store import Store
    from pairs.export import submotion_labels
    from priors.actions import build
    from simulate.faults import FaultConfig
    from simulate.session import simulate_session

    import priors

    faults = FaultConfig.clean() if args.clean else None
    t0 = time.perf_counter()
    diving = sport == "diving"
    train_moves = _dive_moves(FORWARD_AND_TWIST[:args.trials]) if diving else None
    test_moves = _dive_moves(ALL_DIVES) if diving else None
    sim_train = simulate_session(work / "sim-train", sport=sport, athletes=args.train_athletes,
                                 trials=len(train_moves) if diving else args.trials, seed=args.seed_data,
                                 faults=faults, overwrite=True, moves=train_moves, rate_hz=args.rate)
    sim_test = simulate_session(work / "sim-test", sport=sport, athletes=args.test_athletes,
                                trials=len(test_moves) if diving else args.trials, seed=args.seed_data + 1000,
                                faults=faults, overwrite=True, moves=test_moves, rate_hz=args.rate)
    t_sim = time.perf_counter() - t0
    store_dir = work / "store"
    t0 = time.perf_counter()
    with Store.open(store_dir, create=True) as st:
        rep = ingest_paths(sim_train.session_dirs, st)
        sessions = sorted({r.session_id for r in st.trials()})
    if not rep.ok:
        raise SystemExit(f"ingest failed: {rep.failed[0].error}")
    t_ingest = time.perf_counter() - t0
    t0 = time.perf_counter()
    fit_cfg = None
    if args.fit_quick:  # a lighter stage-1 calibration (smoke runs): fewer frames and anneal steps
        from fit.config import FitConfig

        fit_cfg = FitConfig(calib_frames=8, anneal=(1.0, 0.25), calib_iters=3)
    outcomes = [o for sid in sessions for o in fit_store(store_dir, sid, cfg=fit_cfg)]
    t_fit = time.perf_counter() - t0
    t0 = time.perf_counter()
    name = f"value-{sport}"
    built = build(sport=sport, name=name, version="1.0.0", store=store_dir, registry=work / "registry")
    space = priors.load(f"{name}@1.0.0", registry=work / "registry")
    t_build = time.perf_counter() - t0
    ks = {m: s.num_components for m, s in built.artifact.spaces.items()}
    log(f"[{sport}] simulated {len(sim_train.athletes)} training + {len(sim_test.athletes)} held-out athletes "
        f"({t_sim:.0f} s); ingested {len(sessions)} sessions ({t_ingest:.0f} s); fitted {len(outcomes)} trials, "
        f"{sum(o.frames for o in outcomes)} frames ({t_fit:.0f} s); built {name}@1.0.0 from the training athletes "
        f"only: K {ks} ({t_build:.1f} s)")

    train_trials = []
    with Store.open(store_dir, create=False) as st:
        for tid, rec in sorted(st.latest_fits().items()):
            trial = st.trial(tid)
            if trial.kind != "motion" or trial.annotation is None:
                continue
            f = read_fit(st.fit_path(rec.fit_id))
            lab, names = submotion_labels(f.num_frames, trial.annotation.spans(f.num_frames))
            ok = np.asarray(f.frame_valid, bool) & np.isfinite(f.poses).all((1, 2))
            move = next((t.move for t in sim_train.trials if t.trial == trial.name), "")
            train_trials.append((np.asarray(f.poses), np.asarray(f.trans), np.asarray(f.betas), ok,
                                 _relabel(lab, names, _classes(space)), float(f.rate_hz), move))
    test_trials = []
    for t in sim_test.trials:
        if t.kind == "static":
            continue
        tr = t.load_truth()
        T = len(tr.poses)
        lab, names = submotion_labels(T, [(s, e, l) for l, s, e in tr.submotions])
        test_trials.append((np.asarray(tr.poses), np.asarray(tr.trans), np.asarray(tr.betas), np.ones(T, bool),
                            _relabel(lab, names, _classes(space)), float(tr.rate_hz), t.move))
    return {"space": space, "built": built, "train_trials": train_trials, "test_trials": test_trials,
            "store_sessions": sessions, "store_athletes": sorted({t.athlete for t in sim_train.trials}),
            "test_sessions": [f"sim-{sport}-{args.seed_data + 1000}-{a.athlete_id}" for a in sim_test.athletes],
            "timings": {"simulate": t_sim, "ingest": t_ingest, "fit": t_fit, "build": t_build}}


def _classes(space) -> tuple[str, ...]:
    from trainer.prior import GENERAL

    return tuple(str(s) for s in space.submotions if s != GENERAL)


def _film(frames: Frames, body, cfg, split: int):
    from trainer.synthetic import render_poses

    return render_poses(body, frames.poses, frames.trans, frames.betas, frames.labels, frames.names, cfg,
                        split=np.full(len(frames.labels), split, np.uint8))


def _film_cached(folder: Path, resume: bool, frames: Frames, body, cfg, split: int):
    """Film `frames` into folder/pairs.h5, or with `resume` read what an earlier run with the same options filmed
    (rendering is deterministic for a seed; the frame count is checked)."""
    from pairs.format import read_pairs, write_pairs

    path = folder / "pairs.h5"
    if resume and path.exists():
        d = read_pairs(path)
        if len(d) == len(frames.labels) and np.array_equal(d.submotion, frames.labels):
            return d
    d = _film(frames, body, cfg, split)
    write_pairs(folder, d, overwrite=True)
    return d


def _concat(a, b):
    from pairs.format import PairedData

    cat = {k: np.concatenate([getattr(a, k), getattr(b, k)]) for k in
           ("images", "joints2d", "visibility", "bbox", "submotion", "poses", "joints3d", "split")}
    S = min(a.betas.shape[1], b.betas.shape[1])   # fits carry 10 betas, the simulator's truth may carry more
    cat["betas"] = np.concatenate([a.betas[:, :S], b.betas[:, :S]])
    return PairedData(submotions=a.submotions, source="synthetic", meta=dict(a.meta, test=b.meta), **cat)


def _load_model(run: Path, body):
    from trainer.checkpoint import load_checkpoint
    from trainer.prior import PriorTables
    from trainer.training import TrainConfig, build_model

    ck = load_checkpoint(run / "checkpoints" / "last.pt")
    c = ck["config"]
    tables = PriorTables.from_dict(ck["prior"])
    cfg = TrainConfig(prior=c["prior"], data=c["data"], out=str(run), backbone=c["backbone"], width=c["width"],
                      hidden=c["hidden"], no_prior_loss=c["no_prior_loss"])
    model = build_model(tables, body, cfg)
    model.load_state_dict(ck["model"])
    return model.eval(), tables, c


def _predict(model, t: dict, labels=None, batch: int = 128) -> dict:
    import torch

    from trainer.model import normalize_images

    out = {k: [] for k in ("j2d", "j3d", "logits")}
    with torch.no_grad():
        for s in range(0, len(t["images"]), batch):
            x = normalize_images(t["images"][s:s + batch])
            p = model(x, None if labels is None else labels[s:s + batch])
            out["j2d"].append(p.joints2d.numpy()), out["j3d"].append(p.joints3d.numpy())
            out["logits"].append(p.logits.numpy())
    return {k: np.concatenate(v) for k, v in out.items()}


def evaluate_run(run: Path, test_path: Path, body, test: Frames, sport: str, timing: dict | None = None) -> dict:
    """Held-out metrics of a trained run: overall, per sub-motion, per dive group (seen / unseen), classifier.
    timing: {"stay": (M,), "log_prior": (M,)} from the training annotations (`_timing`): the dive-order decode
    with sub-motion durations, on scaled likelihoods where the run's loss was unweighted."""
    from pairs.format import read_pairs
    from trainer.metrics import evaluate
    from trainer.sequence import decode_sequences, log_softmax
    from trainer.training import dataset_tensors

    model, tables, run_cfg = _load_model(run, body)
    t = dataset_tensors(read_pairs(test_path), tables)
    gt2d, vis, sub = t["joints2d"].numpy(), t["visibility"].numpy(), t["submotion"].numpy()
    gt3d = t["joints3d"].numpy()
    auto = _predict(model, t)
    oracle = _predict(model, t, labels=t["submotion"])
    classes = tables.classes
    res = {"auto": evaluate(auto["j2d"], gt2d, vis, sub, classes, auto["logits"].argmax(-1), auto["j3d"], gt3d),
           "oracle": evaluate(oracle["j2d"], gt2d, vis, sub, classes, None, oracle["j3d"], gt3d)}
    groups = {}
    for g in sorted(set(test.group)):
        sel = test.group == g
        groups[g] = evaluate(auto["j2d"][sel], gt2d[sel], vis[sel], sub[sel], classes, None, auto["j3d"][sel],
                             gt3d[sel])
    res["groups"] = groups
    lp = log_softmax(auto["logits"])
    single = lp.argmax(-1)
    order = [classes.index(c) for c in DIVE_ORDER if c in classes] if sport == "diving" else None
    seq = decode_sequences(lp, test.sequence, test.time, order=order, window=9)
    res["cls"] = {"single": _per_class(single, sub, classes), "sequence": _per_class(seq, sub, classes),
                  "confusion": _confusion(single, sub, len(classes)).tolist(), "classes": list(classes),
                  "confusion_sequence": _confusion(seq, sub, len(classes)).tolist(),
                  "sequence_kind": "dive order (Viterbi)" if order is not None else "9-frame window"}
    if order is not None and timing is not None:
        # a balanced loss already divides out the class frequencies; an unweighted one needs them removed
        lprior = timing["log_prior"] if run_cfg.get("class_weights", "none") == "none" else None
        timed = decode_sequences(lp, test.sequence, test.time, order=order, stay=timing["stay"], log_prior=lprior,
                                 required=timing["required"])
        res["cls"]["timed"] = _per_class(timed, sub, classes)
        res["cls"]["confusion_timed"] = _confusion(timed, sub, len(classes)).tolist()
        res["cls"]["timed_kind"] = ("dive order + durations, " + "/".join(classes[i] for i in timing["required"])
                                    + " in every dive" + (", on scaled likelihoods" if lprior is not None else ""))
    return res


def _timing(train_trials, test: Frames, classes, train_labels: np.ndarray) -> dict:
    """What the lab's annotated training trials say about sub-motion timing: the mean run of each sub-motion
    in units of the held-out frames' spacing, as per-frame stay probabilities, and the log label frequencies
    of the filmed training images, and the sub-motions present in every training trial."""
    from trainer.sequence import mean_run_lengths, stay_probabilities

    lab = np.concatenate([tr[4] for tr in train_trials])
    seq = np.concatenate([np.full(len(tr[4]), i) for i, tr in enumerate(train_trials)])
    gaps = [np.diff(np.sort(test.time[test.sequence == s])) for s in np.unique(test.sequence)]
    step = float(np.median(np.concatenate([g for g in gaps if len(g)]))) if any(len(g) for g in gaps) else 1.0
    runs = mean_run_lengths(lab, seq, len(classes), step=step)
    n = np.bincount(train_labels[train_labels >= 0], minlength=len(classes))[:len(classes)].astype(float)
    # sub-motions every annotated training trial holds (every dive takes off, somersaults, enters)
    required = [i for i in range(len(classes)) if all((tr[4] == i).any() for tr in train_trials)]
    return {"stay": stay_probabilities(runs), "log_prior": np.log(np.maximum(n, 1) / max(n.sum(), 1)),
            "mean_runs": runs, "step": step, "required": required}


def _per_class(pred, sub, classes) -> dict:
    known = sub >= 0
    out = {"all": float((pred[known] == sub[known]).mean()) if known.any() else float("nan")}
    for i, c in enumerate(classes):
        sel = sub == i
        out[c] = float((pred[sel] == i).mean()) if sel.any() else float("nan")
    per = [out[c] for c in classes if np.isfinite(out[c])]
    out["mean_per_class"] = float(np.mean(per)) if per else float("nan")   # what a rare class's loss shows in
    return out


def _confusion(pred, sub, m) -> np.ndarray:
    cm = np.zeros((m, m), np.int64)
    known = sub >= 0
    np.add.at(cm, (sub[known], pred[known]), 1)
    return cm


ROWS = {  # name -> (TrainConfig overrides, paper row)
    "w/o L_prior": (dict(no_prior_loss=True), "L_data, Multi, -"),
    "general": (dict(space="general"), "L_prior+L_data, Multi, General"),
    "semantic": (dict(), "L_prior+L_data, Multi, Semantic"),
    "single-task": (dict(cls=0.0), "L_prior+L_data, Single, Semantic"),
}


def _train(name, over, ds: Path, out: Path, space, body, args, seed: int, steps: int, n_train: int, backbone: str):
    from trainer import LossWeights, TrainConfig, train

    over = dict(over)
    cls = over.pop("cls", 1.0)
    epochs = max(1, int(np.ceil(steps * args.batch_size / max(n_train, 1))))
    cfg = TrainConfig(prior=f"{space.name}@{space.version}", data=str(ds), out=str(out), epochs=epochs, seed=seed,
                      batch_size=args.batch_size, lr=args.lr, width=args.width, hidden=args.hidden, backbone=backbone,
                      augment=True, progress=False, val_every=10 ** 6, max_steps=steps,
                      weights=LossWeights(smpl=args.w_smpl, cls=cls), class_weights=args.class_weights, **over)
    t0 = time.perf_counter()
    r = train(cfg, space=space, body_model=body)
    return r, time.perf_counter() - t0


def _fmt_row(label, ev, r, secs) -> str:
    a, o = ev["auto"], ev["oracle"]
    return (f"{label:34s} {a['pck@0.3']:7.3f} {a['pck@0.5']:7.3f} {a['mpjpe_mm']:7.1f} {a['pa_mpjpe_mm']:8.1f} "
            f"{o['pck@0.5']:8.3f} {ev['cls']['single']['all']:6.3f} {ev['cls']['sequence']['all']:6.3f} "
            f"{r.seconds_per_step:6.3f} {r.steps:5d} {secs:6.0f}")


HEADER = (f"{'row (seed)':34s} {'PCK.3':>7s} {'PCK.5':>7s} {'MPJPE':>7s} {'PA-MPJPE':>8s} {'orcPCK.5':>8s} "
          f"{'cls1f':>6s} {'clsSeq':>6s} {'s/step':>6s} {'steps':>5s} {'secs':>6s}")


def _mean_std(vals):
    v = np.asarray(vals, float)
    return f"{v.mean():.3f}" + (f" ± {v.std(ddof=0):.3f}" if len(v) > 1 else "")


def run_sport(sport: str, args, body, work: Path, log, rows, depths, curve, save=lambda results: None) -> dict:
    """One sport: the lab path, filming, the ablation rows, the learning curve; `save(results)` after every run
    (a long run killed part-way keeps what it measured)."""
    from pairs.format import write_pairs
    from trainer.synthetic import SceneConfig

    import shutil

    if (work / ".prior_value").exists() and args.resume:
        pass   # the same seed re-simulates the same bytes: ingest, fit and build find them done
    elif (work / ".prior_value").exists():   # our own scratch folder from an earlier run: start clean
        shutil.rmtree(work)
    elif work.exists() and any(work.iterdir()):
        raise SystemExit(f"{work} exists and is not this bench's scratch folder; give another --work")
    work.mkdir(parents=True, exist_ok=True)
    (work / ".prior_value").write_text("scratch folder of bench/prior_value.py\n")
    lab = lab_path(sport, work, args, log)
    space = lab["space"]
    names = _classes(space)
    rng = np.random.default_rng(args.seed_data)
    n_max = max([args.n_train, args.n_film or 0] + list(curve))   # one filmed set; the rows and sizes take its first n
    train_f = _collect(lab["train_trials"], names, n_max, rng, args.exposure, args.blur_min_deg, contiguous=False)
    test_f = _collect(lab["test_trials"], names, args.n_test, rng, args.exposure, args.blur_min_deg, contiguous=True)
    scene = SceneConfig(size=args.size, seed=args.seed_data, source_px=tuple(args.source_px), clutter=args.clutter,
                        occluder=args.occluder)
    t0 = time.perf_counter()
    perm = np.random.default_rng(args.seed_data + 7).permutation(len(train_f.labels))
    train_f = train_f.take(perm)   # nested subsets for the learning curve: the first n of one order
    train_d = _film_cached(work / "train-all", args.resume, train_f, body, scene, 0)
    test_d = _film_cached(work / "test", args.resume, test_f, body, replace(scene, seed=args.seed_data + 1), 1)
    t_render = time.perf_counter() - t0
    counts = {c: int((test_f.labels == i).sum()) for i, c in enumerate(names)}
    tcounts = {c: int((train_f.labels == i).sum()) for i, c in enumerate(names)}
    log(f"[{sport}] filmed {len(train_f.labels)} training images (fits; {train_f.blurred} motion-blurred) and "
        f"{len(test_f.labels)} held-out images (truth; {test_f.blurred} blurred) at {args.size}px in {t_render:.0f} s "
        f"({1000 * t_render / (len(train_f.labels) + len(test_f.labels)):.0f} ms/image); training per sub-motion "
        f"{tcounts}, held-out {counts}; held-out dive groups "
        f"{ {g: int((test_f.group == g).sum()) for g in sorted(set(test_f.group))} }")
    test_path = work / "test" / "pairs.h5"
    timing = _timing(lab["train_trials"], test_f, names, train_f.labels[:args.n_train]) if sport == "diving" else None
    if timing is not None:
        log(f"[{sport}] sub-motion mean runs from the training annotations, in held-out frame steps of "
            f"{timing['step']:.0f} mocap frames: {dict(zip(names, np.round(timing['mean_runs'], 1).tolist()))}; in every "
            f"training trial: {[names[i] for i in timing['required']]}")

    def dataset(n: int) -> Path:
        sub = train_d.__class__(**{k: getattr(train_d, k)[:n] for k in
                                   ("images", "joints2d", "visibility", "bbox", "submotion", "poses", "betas",
                                    "joints3d", "split")}, submotions=train_d.submotions, meta=train_d.meta,
                                source="synthetic")
        return write_pairs(work / f"data-{n}", _concat(sub, test_d), overwrite=True).parent

    results = {"sport": sport, "timings": dict(lab["timings"], render=t_render), "rows": [], "curve": [],
               "k": {m: s.num_components for m, s in lab["built"].artifact.spaces.items()},
               "n_test": len(test_f.labels), "test_counts": counts, "train_counts": tcounts,
               "store_sessions": lab["store_sessions"], "test_sessions": lab["test_sessions"]}
    ds = dataset(args.n_train)
    log(f"\n[{sport}] held-out athletes, {len(test_f.labels)} frames; n_train {args.n_train}, {args.steps} steps; "
        f"PCK/MPJPE decode in the PREDICTED sub-motion's space, orcPCK.5 in the true one; cls1f: single-frame "
        f"sub-motion accuracy, clsSeq: from the sequence")
    log(HEADER)
    base_done = False
    cw = "" if args.class_weights == "none" else f"-cw{args.class_weights}"
    results["class_weights"] = args.class_weights
    plan = [(r, args.backbone) for r in rows] + [("semantic", d) for d in depths if d != args.backbone]
    for row, backbone in plan:
        over, paper = ROWS[row]
        for seed in args.seeds:
            label = f"{row}{'' if backbone == args.backbone else ' ' + backbone} (s{seed})"
            out = work / "runs" / f"{row.replace('/', '').replace(' ', '_')}-{backbone}-n{args.n_train}-{args.steps}steps{cw}-s{seed}"
            r, secs = _train(row, over, ds, out, space, body, args, seed, args.steps, args.n_train, backbone)
            if not base_done:
                b = r.baseline
                log(f"{'mean-pose baseline':34s} {b['pck@0.3']:7.3f} {b['pck@0.5']:7.3f} {b['mpjpe_mm']:7.1f} "
                    f"{b['pa_mpjpe_mm']:8.1f}")
                results["baseline"] = {k: b[k] for k in ("pck@0.3", "pck@0.5", "mpjpe_mm", "pa_mpjpe_mm")}
                base_done = True
            ev = evaluate_run(out, test_path, body, test_f, sport, timing)
            log(_fmt_row(label, ev, r, secs))
            results["rows"].append({"row": row, "paper": paper, "backbone": backbone, "seed": seed, "eval": ev,
                                    "seconds_per_step": r.seconds_per_step, "steps": r.steps, "seconds": secs,
                                    "load": list(os.getloadavg())})
            save(results)
    _summaries(results, log)
    for n in curve:
        if n > len(train_f.labels):
            log(f"[{sport}] learning curve: {n} images asked, only {len(train_f.labels)} filmed; skipped")
            continue
        dsn = ds if n == args.n_train else dataset(n)
        # a fixed step count, or the same number of epochs at every size (steps = epochs * n / batch)
        steps = args.steps if args.curve_epochs is None else max(1, int(round(args.curve_epochs * n / args.batch_size)))
        for row in ("w/o L_prior", "semantic"):
            for seed in args.curve_seeds:
                prev = [x for x in results["rows"] if n == args.n_train and x["row"] == row and x["seed"] == seed
                        and x["backbone"] == args.backbone and x["steps"] == steps]
                if prev:
                    ev, secs = prev[0]["eval"], prev[0]["seconds"]
                else:
                    out = work / "runs" / f"curve-{row.replace('/', '').replace(' ', '_')}-n{n}-{steps}steps{cw}-s{seed}"
                    r, secs = _train(row, ROWS[row][0], dsn, out, space, body, args, seed, steps, n, args.backbone)
                    ev = evaluate_run(out, test_path, body, test_f, sport, timing)
                    log(_fmt_row(f"curve n={n} {row} (s{seed})", ev, r, secs))
                results["curve"].append({"n": n, "row": row, "seed": seed, "steps": steps,
                                         "epochs": steps * args.batch_size / n, "pck@0.5": ev["auto"]["pck@0.5"],
                                         "pck@0.3": ev["auto"]["pck@0.3"], "pa_mpjpe_mm": ev["auto"]["pa_mpjpe_mm"],
                                         "mpjpe_mm": ev["auto"]["mpjpe_mm"], "cls": ev["cls"]["single"]["all"],
                                         "cls_seq": ev["cls"]["sequence"]["all"], "seconds": secs,
                                         "cls_timed": ev["cls"].get("timed", {}).get("all"),
                                         "unseen_pck@0.5": ev["groups"].get(UNSEEN_GROUP, {}).get("pck@0.5")})
                save(results)
    if results["curve"]:
        log(f"\n[{sport}] learning curve ({'%g epochs' % args.curve_epochs if args.curve_epochs else '%d steps' % args.steps}"
            f" each, seeds {args.curve_seeds}): PCK@0.5 / PA-MPJPE mm"
            + (" / unseen dive group PCK@0.5" if sport == "diving" else ""))
        for n in sorted({c["n"] for c in results["curve"]}):
            parts = []
            for row in ("w/o L_prior", "semantic"):
                c = [x for x in results["curve"] if x["n"] == n and x["row"] == row]
                s = f"{row}: {_mean_std([x['pck@0.5'] for x in c])} / {np.mean([x['pa_mpjpe_mm'] for x in c]):.1f}"
                if sport == "diving" and c[0]["unseen_pck@0.5"] is not None:
                    s += f" / {_mean_std([x['unseen_pck@0.5'] for x in c])}"
                parts.append(s)
            log(f"  n={n:5d} ({c[0]['steps']} steps)  " + "   ".join(parts))
    return results


def _summaries(results: dict, log) -> None:
    rows = results["rows"]
    if not rows:
        return
    keys = sorted({(x["row"], x["backbone"]) for x in rows}, key=lambda k: [r["row"] for r in rows].index(k[0]))
    log(f"\n[{results['sport']}] mean ± std over seeds (PCK@0.3, PCK@0.5, PA-MPJPE; per sub-motion PCK@0.5; "
        "per dive group PCK@0.5)")
    for row, bb in keys:
        xs = [x["eval"] for x in rows if x["row"] == row and x["backbone"] == bb]
        per = {c: _mean_std([e["auto"]["per_submotion"][c]["pck@0.5"] for e in xs])
               for c in xs[0]["auto"]["per_submotion"]}
        grp = {str(g): _mean_std([e["groups"][g]["pck@0.5"] for e in xs]) for g in xs[0]["groups"]}
        log(f"  {row} {bb}: {_mean_std([e['auto']['pck@0.3'] for e in xs])}, "
            f"{_mean_std([e['auto']['pck@0.5'] for e in xs])}, "
            f"{np.mean([e['auto']['pa_mpjpe_mm'] for e in xs]):.1f} mm; {per}; groups {grp}")
    mt = [x["eval"]["cls"] for x in rows if x["row"] == "semantic"]
    if mt:
        log(f"  sub-motion accuracy per class (semantic, multi-task; single frame -> {mt[0]['sequence_kind']}): "
            + ", ".join(f"{c} {_mean_std([m['single'][c] for m in mt])} -> {_mean_std([m['sequence'][c] for m in mt])}"
                        for c in mt[0]["classes"]))
        log(f"  confusion (rows true, cols predicted, single frame, seed {rows[0]['seed']}): {mt[0]['confusion']}")


def markdown(results: list[dict]) -> str:
    """The figures as Markdown tables (docs/results.md): mean ± std over seeds per row."""
    def ms(xs, f="{:.3f}"):
        v = np.asarray(xs, float)
        return f.format(v.mean()) + (" ± " + f.format(v.std()) if len(v) > 1 else "")

    def acc(e, kind):   # overall accuracy (mean of the per-class accuracies)
        per = [a["cls"][kind].get("mean_per_class") for a in e]
        return ms([a["cls"][kind]["all"] for a in e]) + (f" ({ms(per)})" if None not in per else "")

    lines = []
    for res in results:
        rows = res["rows"]
        if not rows:
            continue
        sport = res["sport"]
        classes = rows[0]["eval"]["cls"]["classes"]
        lines += [f"**{sport}** ({res['n_test']} held-out frames; steps {rows[0]['steps']})", "",
                  "| row (Tab. 2) | backbone | seeds | PCK@0.3 | PCK@0.5 | MPJPE mm | PA-MPJPE mm | PCK@0.5, true sub-motion's space "
                  "| sub-motion acc. 1 frame (mean per class) | sequence | sequence + durations | s/step |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        b = res["baseline"]
        lines.append(f"| mean-pose baseline | | | {b['pck@0.3']:.3f} | {b['pck@0.5']:.3f} | {b['mpjpe_mm']:.0f} | "
                     f"{b['pa_mpjpe_mm']:.0f} | | | | | |")
        keys = []
        for x in rows:
            if (x["row"], x["backbone"]) not in keys:
                keys.append((x["row"], x["backbone"]))
        for row, bb in keys:
            xs = [x for x in rows if x["row"] == row and x["backbone"] == bb]
            e = [x["eval"] for x in xs]
            lines.append(f"| {row} ({xs[0]['paper']}) | {bb} | {len(xs)} | {ms([a['auto']['pck@0.3'] for a in e])} | "
                         f"{ms([a['auto']['pck@0.5'] for a in e])} | {ms([a['auto']['mpjpe_mm'] for a in e], '{:.0f}')} | "
                         f"{ms([a['auto']['pa_mpjpe_mm'] for a in e], '{:.0f}')} | {ms([a['oracle']['pck@0.5'] for a in e])} | "
                         f"{acc(e, 'single')} | {acc(e, 'sequence')} | "
                         f"{acc(e, 'timed') if all('timed' in a['cls'] for a in e) else ''} | "
                         f"{np.mean([x['seconds_per_step'] for x in xs]):.2f} |")
        lines += ["", f"Per sub-motion ({sport}): PCK@0.5 (predicted sub-motion's space) and the classifier's accuracy, "
                  "single frame -> sequence (-> sequence + durations); per dive group PCK@0.5", "",
                  "| row | " + " | ".join(f"{c} (n={res['test_counts'][c]})" for c in classes) + " | groups |",
                  "|---|" + "---|" * (len(classes) + 1)]
        for row, bb in keys:
            e = [x["eval"] for x in rows if x["row"] == row and x["backbone"] == bb]
            cells = []
            for c in classes:
                pk = [a["auto"]["per_submotion"][c]["pck@0.5"] for a in e if c in a["auto"]["per_submotion"]]
                timed = (f" -> {ms([a['cls']['timed'][c] for a in e])}" if all('timed' in a['cls'] for a in e) else "")
                cells.append(f"{ms(pk)}; acc {ms([a['cls']['single'][c] for a in e])} -> "
                             f"{ms([a['cls']['sequence'][c] for a in e])}{timed}")
            grp = ", ".join(f"{g}: {ms([a['groups'][g]['pck@0.5'] for a in e])}" for g in e[0]["groups"])
            lines.append(f"| {row} {bb} | " + " | ".join(cells) + f" | {grp} |")
        if res["curve"]:
            lines += ["", f"Learning curve ({sport}): PCK@0.5 / PA-MPJPE mm / unseen group PCK@0.5 / sub-motion acc. "
                      "1 frame", "", "| labelled training images (steps, epochs) | seeds | w/o L_prior | semantic |",
                      "|---|---|---|---|"]
            for n in sorted({c["n"] for c in res["curve"]}):
                cells = []
                for row in ("w/o L_prior", "semantic"):
                    c = [x for x in res["curve"] if x["n"] == n and x["row"] == row]
                    u = [x["unseen_pck@0.5"] for x in c if x["unseen_pck@0.5"] is not None]
                    cells.append(f"{ms([x['pck@0.5'] for x in c])} / {ms([x['pa_mpjpe_mm'] for x in c], '{:.0f}')}"
                                 + (f" / {ms(u)}" if u else "") + (f" / {ms([x['cls'] for x in c])}" if "cls" in c[0] else ""))
                c0 = [x for x in res["curve"] if x["n"] == n][0]
                st = c0.get("steps", rows[0]["steps"])
                lines.append(f"| {n} ({st}, {st * 32 / n if 'epochs' not in c0 else c0['epochs']:.1f}) | "
                             f"{len({x['seed'] for x in res['curve'] if x['n'] == n})} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    from trainer.training import CLASS_WEIGHTS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tiny", action="store_true", help="smoke size: 2+1 athletes, 1 dive, 48 images, 2 steps, 1 seed")
    ap.add_argument("--sports", nargs="+", default=["diving", "boxing"], choices=("diving", "boxing", "gymnastics"))
    ap.add_argument("--train-athletes", type=int, default=3)
    ap.add_argument("--test-athletes", type=int, default=2)
    ap.add_argument("--trials", type=int, default=4, help="dives per training athlete (forward + twist groups; "
                    "held-out athletes do all five dives) / boxing rounds per athlete")
    ap.add_argument("--rate", type=float, default=120.0, help="mocap rate, Hz")
    ap.add_argument("--fit-quick", action="store_true", help="a lighter fit calibration (smoke runs)")
    ap.add_argument("--clean", action="store_true", help="simulate clean markers (default: the simulator's faults)")
    ap.add_argument("--n-train", type=int, default=800, help="labelled training images of the ablation rows")
    ap.add_argument("--n-film", type=int, default=None, help="training images to film (default: the largest of "
                    "--n-train and --curve); runs on one --work folder must agree on it to reuse the filmed images")
    ap.add_argument("--n-test", type=int, default=300, help="held-out images (every k-th frame of every trial)")
    ap.add_argument("--curve", type=int, nargs="*", default=[100, 300, 800], help="learning-curve sizes")
    ap.add_argument("--curve-seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--curve-epochs", type=float, default=None,
                    help="train each learning-curve size for this many epochs (steps = epochs * n / batch); "
                         "default: --steps at every size")
    ap.add_argument("--class-weights", default="balanced", choices=CLASS_WEIGHTS,
                    help="sub-motion cross-entropy weighting (TrainConfig.class_weights; 'none' is the paper's)")
    ap.add_argument("--rows", nargs="+", default=list(ROWS), choices=list(ROWS))
    ap.add_argument("--sport2-rows", nargs="+", default=["w/o L_prior", "semantic"], choices=list(ROWS),
                    help="rows for the second and later sports")
    ap.add_argument("--depth", nargs="*", default=[], help="extra backbones for the semantic row (e.g. resnet34)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--seed-data", type=int, default=0)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--source-px", type=int, nargs=2, default=[64, 128])
    ap.add_argument("--clutter", type=int, default=6)
    ap.add_argument("--occluder", type=float, default=0.3)
    ap.add_argument("--exposure", type=float, default=1 / 60, help="seconds (motion blur)")
    ap.add_argument("--blur-min-deg", type=float, default=2.0)
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--width", type=int, default=16)
    ap.add_argument("--hidden", type=int, default=256)
    ap.add_argument("--backbone", default="resnet18")
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--w-smpl", type=float, default=0.0, help="L_smpl weight (0: 2D supervision, the paper's Tab. 2)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--work", type=Path, default=None)
    ap.add_argument("--resume", action="store_true",
                    help="reuse --work's store, fits and prior from an earlier run with the same data options")
    ap.add_argument("--report", type=Path, default=None, help="print an earlier --json's figures as Markdown tables")
    ap.add_argument("--json", type=Path, default=None, help="write every figure here")
    tiny = dict(train_athletes=1, test_athletes=1, trials=1, rate=60.0, fit_quick=True, n_train=40, n_test=24,
                curve=[], steps=2, seeds=[0], curve_seeds=[0], rows=["w/o L_prior", "semantic"],
                sport2_rows=["semantic"], clean=True, batch_size=8, width=8, hidden=32)
    if "--tiny" in (sys.argv[1:] if argv is None else argv):  # smoke sizes; flags given still win
        ap.set_defaults(**tiny)
    args = ap.parse_args(argv)
    if args.report is not None:   # only format what an earlier run wrote with --json
        print(markdown(json.loads(args.report.read_text())))
        return 0

    import logging
    import tempfile

    import torch

    logging.basicConfig(level=logging.WARNING)
    torch.set_num_threads(args.threads)
    from body import load_body_model

    work = args.work or Path(tempfile.mkdtemp(prefix="sportscap-prior-value-"))
    body = load_body_model("default")
    t_all = time.perf_counter()

    def log(s):
        print(s, flush=True)

    log(f"prior_value: {' '.join(sys.argv[1:]) or '(defaults)'}; work {work}")
    out = []

    def save(current):
        if args.json:
            from core.atomic import atomic_write_text

            atomic_write_text(args.json, json.dumps(out + [current], indent=1, default=float) + "\n")

    for i, sport in enumerate(args.sports):
        rows = args.rows if i == 0 else args.sport2_rows
        res = run_sport(sport, args, body, work / sport, log, rows, args.depth if i == 0 else [],
                        args.curve if i == 0 else [], save)
        out.append(res)
    log(f"\ntotal {time.perf_counter() - t_all:.0f} s; load average {open('/proc/loadavg').read().split()[:3]}")
    log("\n" + markdown(out))
    if args.json:
        from core.atomic import atomic_write_text

        atomic_write_text(args.json, json.dumps(out, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
