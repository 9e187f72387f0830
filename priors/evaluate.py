"""Held-out evaluation of embedding spaces (athletes, or trials for a one-athlete lab): reconstruction error
vs K, per-bin vs general at equal K.

Errors are means over frames and joints: degrees of geodesic angle for rotation representations (plus mm
of root-relative joints through the body model when one is given), mm for joints3d, normalized units for
joints2d. Each space is evaluated with PCA fit on the training athletes only; at most `eval_max_frames`
held-out frames per space are used (evenly strided), and at most MM_MAX_FRAMES of them for the mm figures.
"""
from __future__ import annotations

import math

import numpy as np

from priors.pca import StreamingPCA
from priors.representations import (JointModel, Representation, features_to_rotvecs, poses_to_features,
                                    reconstruction_error)
from body.rotations import rotvec_to_unitquat, unitquat_angle
from priors.taxonomy import GENERAL

K_GRID = (1, 2, 3, 4, 5, 6, 8, 10, 12, 15, 20, 25, 30)
MM_MAX_FRAMES = 2000


def _curve(pca: StreamingPCA, X: np.ndarray, ks, rep: Representation, jm: JointModel | None):
    alpha = pca.transform(X)
    err, err_mm = [], []
    N = len(X)
    mm_rows = slice(0, min(N, MM_MAX_FRAMES))
    with_mm = rep.is_rotation and jm is not None
    if rep.is_rotation:
        q_true = rotvec_to_unitquat(X.reshape(N, -1, 3))  # once, not per K
    if with_mm:
        j_true = jm.joints(features_to_rotvecs(X[mm_rows], rep))
    for k in ks:
        recon = alpha[:, :k] @ pca.components_[:k] + pca.mean_
        if rep.is_rotation:
            err.append(float(np.degrees(unitquat_angle(q_true, rotvec_to_unitquat(recon.reshape(N, -1, 3)))).mean()))
        else:
            err.append(reconstruction_error(X, recon, rep))
        if with_mm:
            j = jm.joints(features_to_rotvecs(recon[mm_rows], rep))
            err_mm.append(float(np.linalg.norm(j - j_true, axis=-1).mean() * 1000.0))
    return err, (err_mm or None)


def _held_out_features(hb, taxonomy, rep, refs, jm, config):
    """Per bin: (features with the bin's reference, features with the general reference); and the general set."""
    counts = {m: 0 for m in taxonomy.submotions}
    for b in hb:
        for idx, n in zip(*np.unique(b.labels, return_counts=True)):
            counts[taxonomy.submotions[idx]] += int(n)
    total = sum(counts.values())
    cap = max(int(config.eval_max_frames), 1)
    stride = {m: max(1, math.ceil(n / cap)) for m, n in counts.items()}
    g_stride = max(1, math.ceil(total / cap))
    offset = {m: 0 for m in counts}
    g_off = 0
    per_bin = {m: ([], []) for m in counts}
    general = []
    for b in hb:
        poses = b.poses()
        pos = g_off + np.arange(len(poses))
        g_off += len(poses)
        gsel = poses[pos % g_stride == 0]
        if len(gsel):
            general.append(poses_to_features(gsel, rep, reference=refs[GENERAL], joint_model=jm, views=config.views))
        for idx in np.unique(b.labels):
            m = taxonomy.submotions[idx]
            p = poses[b.labels == idx]
            keep = (offset[m] + np.arange(len(p))) % stride[m] == 0
            offset[m] += len(p)
            p = p[keep]
            if len(p):
                per_bin[m][0].append(poses_to_features(p, rep, reference=refs[m], joint_model=jm, views=config.views))
                per_bin[m][1].append(poses_to_features(p, rep, reference=refs[GENERAL], joint_model=jm,
                                                       views=config.views))
    cat = lambda xs: np.concatenate(xs) if xs else np.zeros((0, rep.dim))  # noqa: E731
    return {m: (cat(a), cat(g)) for m, (a, g) in per_bin.items()}, cat(general)


def evaluate_spaces(held_binned, taxonomy, rep: Representation, train_pca: dict, spaces: dict, refs: dict,
                    jm: JointModel | None, config) -> dict:
    """The evaluation stored in the artifact under /evaluation (JSON); see the module docstring.
    held_binned: the binned sequences of the held-out athletes (or trials); train_pca: spaces fit without them."""
    ks = [k for k in sorted(set(K_GRID) | {sp.num_components for sp in spaces.values()}) if k <= rep.dim]
    per_bin, general = _held_out_features(held_binned, taxonomy, rep, refs, jm, config)
    units = {"rad": "deg", "m": "mm"}.get(rep.units, rep.units)
    out: dict = {"units": units, "k": ks, "bins": list(taxonomy.submotions), "spaces": {}, "per_bin_vs_general": {}, "summary": {},
                 "mm_available": bool(rep.is_rotation and jm is not None) or rep.name == "joints3d"}
    gp = train_pca.get(GENERAL)
    if gp is not None and len(general):
        err, mm = _curve(gp, general, ks, rep, jm)
        out["spaces"][GENERAL] = {"n_frames": int(len(general)), "error": err, "error_mm": mm,
                                  "k_selected": spaces[GENERAL].num_components}
    for m in taxonomy.submotions:
        X_bin, X_gen = per_bin[m]
        if m not in train_pca or m not in spaces or len(X_bin) == 0 or gp is None:
            continue
        e_bin, mm_bin = _curve(train_pca[m], X_bin, ks, rep, jm)
        e_gen, mm_gen = _curve(gp, X_gen, ks, rep, jm)
        out["spaces"][m] = {"n_frames": int(len(X_bin)), "error": e_bin, "error_mm": mm_bin,
                            "k_selected": spaces[m].num_components}
        out["per_bin_vs_general"][m] = {"n_frames": int(len(X_bin)), "bin": e_bin, "general": e_gen,
                                        "bin_mm": mm_bin, "general_mm": mm_gen}
        # the general space's error at its own K on this bin's frames, and the K the bin space needs for it
        k_gen = spaces[GENERAL].num_components
        target = _interp(ks, e_gen, k_gen)
        k_bin = next((k for k, e in zip(ks, e_bin) if e <= target), None)
        out["summary"][m] = {"k_general": k_gen, "general_error_at_k_general": target,
                             "k_bin_for_same_error": k_bin, "k_bin_selected": spaces[m].num_components}
    return out


def _interp(ks, errs, k):
    return float(errs[ks.index(k)]) if k in ks else float(np.interp(k, ks, errs))


def _table(evaluation: dict, key: str, gen_key: str, units: str, max_rows: int) -> list[str]:
    ks = evaluation["k"]
    cmp = evaluation["per_bin_vs_general"]
    bins = in_taxonomy_order(evaluation, cmp)
    gen = evaluation["spaces"].get(GENERAL, {}).get(gen_key)
    lines = [f"{held_out_line(evaluation)}; mean per-joint error in "
             f"{units} (per-bin space / general space, equal K)",
             f"{'K':>4} " + " ".join(f"{m:>20}" for m in bins) + f" {'general (all bins)':>20}"]
    for i, k in enumerate(ks[:max_rows]):
        cells = [f"{cmp[m][key][i]:9.3f} /{cmp[m]['general' + key[3:]][i]:9.3f}" for m in bins]
        lines.append(f"{k:>4} " + " ".join(f"{c:>20}" for c in cells) + (f" {gen[i]:20.3f}" if gen else ""))
    return lines


def in_taxonomy_order(evaluation: dict, present) -> list[str]:
    """The sub-motions of `present` (keys of a per-bin dict) in taxonomy order: the JSON stored in an
    artifact comes back with its keys sorted."""
    bins = evaluation.get("bins") or list(present)
    return [m for m in bins if m in present] + [m for m in present if m not in bins]


def held_out_names(evaluation: dict) -> list[str]:
    """The held-out athletes (or trials); artifacts built before `split_by` carry `held_out_athletes` only."""
    return list(evaluation.get("held_out", evaluation.get("held_out_athletes", [])))


def held_out_line(evaluation: dict) -> str:
    """'held-out athletes: A, B' (or 'held-out trials: ...')."""
    return f"held-out {evaluation.get('split_by', 'athlete')}s: {', '.join(held_out_names(evaluation)) or '-'}"


def format_evaluation(evaluation: dict, max_rows: int = 12) -> str:
    """Plain-text tables: K, then per bin 'bin / general' held-out error (and in mm through the body model
    for rotation spaces); then one summary line per bin."""
    if not evaluation.get("per_bin_vs_general"):
        return f"evaluation: {evaluation.get('skipped', 'none')}"
    units = evaluation["units"]
    lines = _table(evaluation, "bin", "error", units, max_rows)
    first = next(iter(evaluation["per_bin_vs_general"].values()))
    if first.get("bin_mm"):
        lines += _table(evaluation, "bin_mm", "error_mm", "mm, joints through the body model", max_rows)
    for m in in_taxonomy_order(evaluation, evaluation["summary"]):
        s = evaluation["summary"][m]
        own = s["k_bin_for_same_error"]
        reach = f"reaches it with K={own}" if own is not None else f"does not reach it up to K={max(evaluation['k'])}"
        lines.append(f"{m}: general space needs K={s['k_general']} for {s['general_error_at_k_general']:.3f} {units}; "
                     f"the {m} space {reach} (its variance-threshold K={s['k_bin_selected']})")
    return "\n".join(lines)


__all__ = ["K_GRID", "evaluate_spaces", "format_evaluation", "held_out_line", "held_out_names",
           "in_taxonomy_order"]
