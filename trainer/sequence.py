"""Sub-motion labels from a frame SEQUENCE: what one frame cannot tell, its neighbours or the sport's order can.

A single frame at the boundary of two sub-motions (the last take-off frame, arms up and body straight, and
the entry's inverted line) can look alike once the camera turns; over a trial the order of the sub-motions
is fixed (a dive is take-off, somersault, [twist], entry). `ordered_decode` is the best labelling of a
trial whose labels follow a given order, each sub-motion one contiguous run, any of them possibly absent
(a left-to-right Viterbi over the classifier's per-frame log-probabilities). `smooth_decode` is for sports
without a fixed order (boxing combinations): the argmax of log-probabilities averaged over a window of
neighbouring frames. `decode_sequences` applies either to every trial of a set (frames sorted by time).
"""
from __future__ import annotations

import numpy as np

__all__ = ["decode_sequences", "log_softmax", "ordered_decode", "smooth_decode"]


def log_softmax(logits: np.ndarray) -> np.ndarray:
    z = np.asarray(logits, np.float64)
    z = z - z.max(-1, keepdims=True)
    return z - np.log(np.exp(z).sum(-1, keepdims=True))


def ordered_decode(log_probs: np.ndarray, order) -> np.ndarray:
    """log_probs: (T, M) per-frame class log-probabilities in time order; order: class indices in the
    order they must appear (classes not listed are never chosen). -> (T,) labels maximizing the summed
    log-probability subject to that order (non-decreasing position in `order`)."""
    lp = np.asarray(log_probs, np.float64)[:, list(order)]          # (T, R) in rank order
    T, R = lp.shape
    if T == 0:
        return np.zeros(0, np.int64)
    score = np.empty((T, R))
    back = np.empty((T, R), np.int64)   # the rank held at t - 1 on the best path into (t, r)
    score[0] = lp[0]
    back[0] = np.arange(R)
    ranks = np.arange(R)
    for t in range(1, T):  # the recursion is sequential in time; each step is vectorized over ranks
        prev = score[t - 1]
        best = np.maximum.accumulate(prev)                            # best over ranks <= r
        arg = np.maximum.accumulate(np.where(prev == best, ranks, -1))  # the latest rank attaining it
        score[t] = lp[t] + best
        back[t] = arg
    r = int(np.argmax(score[-1]))
    path = np.empty(T, np.int64)
    for t in range(T - 1, -1, -1):
        path[t] = r
        r = int(back[t, r])
    return np.asarray(order, np.int64)[path]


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
                     window: int = 5) -> np.ndarray:
    """Per-frame labels for a set of frames from many trials. sequence: (N,) trial id per frame; time: (N,)
    frame index (sorts each trial). order: class order for `ordered_decode`, None for `smooth_decode`."""
    lp = np.asarray(log_probs, np.float64)
    out = np.empty(len(lp), np.int64)
    seq = np.asarray(sequence)
    for s in np.unique(seq):
        idx = np.flatnonzero(seq == s)
        idx = idx[np.argsort(np.asarray(time)[idx], kind="stable")]
        out[idx] = ordered_decode(lp[idx], order) if order is not None else smooth_decode(lp[idx], window)
    return out
