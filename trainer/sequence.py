"""Sub-motion labels from a frame SEQUENCE: what one frame cannot tell, its neighbours or the sport's order can.

A single frame at the boundary of two sub-motions (the last take-off frame, arms up and body straight, and
the entry's inverted line) can look alike once the camera turns; over a trial the order of the sub-motions
is fixed (a dive is take-off, somersault, [twist], entry). `ordered_decode` is the best labelling of a
trial whose labels follow a given order, each sub-motion one contiguous run, any of them possibly absent
(a left-to-right Viterbi over the classifier's per-frame log-probabilities). `smooth_decode` is for sports
without a fixed order (boxing combinations): the argmax of log-probabilities averaged over a window of
neighbouring frames. `decode_sequences` applies either to every trial of a set (frames sorted by time).

Two optional pieces of what a lab knows from its annotated training trials: the sub-motions' durations
(`stay_probabilities`: a left-to-right HMM whose expected run in sub-motion r is its mean annotated length,
so a 4-frame entry is not stretched over half the trial, nor a twist squeezed to one frame) and the training
label frequencies (`log_prior`: the classifier's posteriors divided by the class prior are scaled
likelihoods, the HMM's emission; without it a classifier trained on frequent take-offs and somersaults
keeps pulling the path into them).
"""
from __future__ import annotations

import numpy as np

__all__ = ["decode_sequences", "log_softmax", "mean_run_lengths", "ordered_decode", "smooth_decode",
           "stay_probabilities"]


def log_softmax(logits: np.ndarray) -> np.ndarray:
    z = np.asarray(logits, np.float64)
    z = z - z.max(-1, keepdims=True)
    return z - np.log(np.exp(z).sum(-1, keepdims=True))


def ordered_decode(log_probs: np.ndarray, order, stay=None, required=()) -> np.ndarray:
    """log_probs: (T, M) per-frame class log-probabilities (or scaled log-likelihoods) in time order; order:
    class indices in the order they must appear (classes not listed are never chosen). stay: None, or (M,)
    per-frame probabilities of staying in each class (`stay_probabilities`; a move to any later class costs
    log(1 - stay), staying log(stay)). required: classes every trial holds (at least one frame each, when the
    trial has as many frames; every dive takes off, somersaults and enters, only some twist). -> (T,) labels
    maximizing the summed log-probability (plus the transition terms) subject to that order (non-decreasing
    position in `order`)."""
    order = list(order)
    lp = np.asarray(log_probs, np.float64)[:, order]          # (T, R) in rank order
    T, R = lp.shape
    if T == 0:
        return np.zeros(0, np.int64)
    req = set(required)
    need = np.array([c in req for c in order])
    if need.sum() > T:   # too short a trial to hold them all: drop the requirement rather than fail
        need[:] = False
    # A[r', r]: log transition; a move may skip ranks, never a required one
    before = np.concatenate([[0], np.cumsum(need)])                 # required ranks strictly before each rank
    ranks = np.arange(R)
    skipped = before[ranks][None, :] - before[ranks + 1][:, None]   # required ranks strictly between r' and r
    A = np.where((ranks[:, None] < ranks[None, :]) & (skipped == 0), 0.0, -np.inf)
    np.fill_diagonal(A, 0.0)
    if stay is not None:
        st = np.clip(np.asarray(stay, np.float64)[order], 1e-6, 1 - 1e-6)
        A = A + np.where(np.eye(R, dtype=bool), np.log(st)[:, None], np.log1p(-st)[:, None])   # from row r'
    score = np.empty((T, R))
    back = np.empty((T, R), np.int64)   # the rank held at t - 1 on the best path into (t, r)
    score[0] = np.where(before[:-1] == 0, lp[0], -np.inf)          # start before or at the first required rank
    back[0] = ranks
    for t in range(1, T):  # the recursion is sequential in time; each step is vectorized over ranks
        cand = score[t - 1][:, None] + A                             # (R', R)
        arg = R - 1 - np.argmax(cand[::-1], axis=0)                  # on ties the latest rank (stay)
        score[t] = lp[t] + cand[arg, ranks]
        back[t] = arg
    last = np.where(before[R] - before[1:] == 0, score[-1], -np.inf)   # end after the last required rank
    r = int(np.argmax(last))
    path = np.empty(T, np.int64)
    for t in range(T - 1, -1, -1):
        path[t] = r
        r = int(back[t, r])
    return np.asarray(order, np.int64)[path]


def mean_run_lengths(labels: np.ndarray, sequence: np.ndarray, num_classes: int, step: float = 1.0) -> np.ndarray:
    """(M,) mean length of each class's contiguous runs in labelled trials, in units of `step` frames (the
    spacing of the frames to be decoded). labels: (N,) per frame in time order within each trial, -1 for
    unlabelled; sequence: (N,) trial id. Classes never seen get NaN."""
    lab, seq = np.asarray(labels, np.int64), np.asarray(sequence)
    new = np.ones(len(lab), bool)
    new[1:] = (lab[1:] != lab[:-1]) | (seq[1:] != seq[:-1])   # a run starts
    starts = np.flatnonzero(new)
    lengths = np.diff(np.append(starts, len(lab)))
    cls = lab[starts]
    keep = cls >= 0
    total = np.bincount(cls[keep], lengths[keep], minlength=num_classes)[:num_classes]
    runs = np.bincount(cls[keep], minlength=num_classes)[:num_classes]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(runs > 0, total / np.maximum(runs, 1) / step, np.nan)


def stay_probabilities(mean_runs: np.ndarray) -> np.ndarray:
    """(M,) -> (M,) per-frame stay probability of a geometric duration with the given mean run length
    (1 - 1 / L, L >= 1); classes without a length (NaN) get 0.5."""
    L = np.asarray(mean_runs, np.float64)
    return np.where(np.isfinite(L), 1.0 - 1.0 / np.maximum(L, 1.0 + 1e-6), 0.5)


def smooth_decode(log_probs: np.ndarray, window: int = 5) -> np.ndarray:
    """(T, M) -> (T,) argmax of the log-probabilities averaged over `window` neighbouring frames (centred,
    shrinking at the ends)."""
    lp = np.asarray(log_probs, np.float64)
    T = len(lp)
    if T == 0:
        return np.zeros(0, np.int64)
    h = max(0, int(window) // 2)
    c = np.concatenate([np.zeros((1, lp.shape[1])), np.cumsum(lp, 0)])
    lo = np.clip(np.arange(T) - h, 0, T)
    hi = np.clip(np.arange(T) + h + 1, 0, T)
    return ((c[hi] - c[lo]) / (hi - lo)[:, None]).argmax(-1)


def decode_sequences(log_probs: np.ndarray, sequence: np.ndarray, time: np.ndarray, order=None,
                     window: int = 5, stay=None, log_prior=None, required=()) -> np.ndarray:
    """Per-frame labels for a set of frames from many trials. sequence: (N,) trial id per frame; time: (N,)
    frame index (sorts each trial). order: class order for `ordered_decode` (with `stay`, (M,) or None, and
    `required`),
    None for `smooth_decode`. log_prior: (M,) log class frequencies of the classifier's training set,
    subtracted from the log-probabilities first (scaled likelihoods), or None."""
    lp = np.asarray(log_probs, np.float64)
    if log_prior is not None:
        lp = lp - np.asarray(log_prior, np.float64)
    out = np.empty(len(lp), np.int64)
    seq = np.asarray(sequence)
    for s in np.unique(seq):
        idx = np.flatnonzero(seq == s)
        idx = idx[np.argsort(np.asarray(time)[idx], kind="stable")]
        out[idx] = ordered_decode(lp[idx], order, stay, required) if order is not None else smooth_decode(lp[idx], window)
    return out
