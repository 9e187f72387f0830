"""Sub-motion labels from a sequence (trainer.sequence): the order decode and the windowed decode."""
from __future__ import annotations

import numpy as np

from trainer.sequence import decode_sequences, log_softmax, ordered_decode, smooth_decode


def _noisy(truth, m, flip, seed=0):
    """Log-probs that favour the true class by 1 nat, except at `flip` frames where a wrong class wins."""
    rng = np.random.default_rng(seed)
    z = rng.normal(0, 0.1, (len(truth), m))
    z[np.arange(len(truth)), truth] += 1.0
    for t, wrong in flip:
        z[t, wrong] += 2.0
    return log_softmax(z)


def test_the_order_decode_recovers_an_ordered_trial_the_argmax_gets_wrong():
    truth = np.repeat([0, 1, 3], [10, 12, 6])          # take-off, somersault, entry: no twist in this dive
    lp = _noisy(truth, 4, flip=[(3, 3), (15, 0), (16, 2), (25, 1)])
    assert (lp.argmax(-1) != truth).sum() == 4
    got = ordered_decode(lp, [0, 1, 2, 3])
    np.testing.assert_array_equal(got, truth)
    assert (np.diff(got) >= 0).all()


def test_the_order_decode_never_leaves_the_order_or_picks_an_unlisted_class():
    lp = log_softmax(np.random.default_rng(1).normal(0, 2, (40, 4)))
    got = ordered_decode(lp, [2, 0, 3])                # a custom order; class 1 is not allowed
    rank = {2: 0, 0: 1, 3: 2}
    assert set(got) <= {0, 2, 3}
    assert (np.diff([rank[g] for g in got]) >= 0).all()
    # it is the best such labelling: no ordered labelling found by brute force over cut points scores higher
    best = max(lp[:a, 2].sum() + lp[a:b, 0].sum() + lp[b:, 3].sum() for a in range(41) for b in range(a, 41))
    assert np.isclose(lp[np.arange(40), got].sum(), best)


def test_the_window_decode_removes_isolated_flips_and_keeps_real_changes():
    truth = np.array([0] * 10 + [2] * 10 + [1] * 10)   # boxing: any order
    lp = _noisy(truth, 4, flip=[(4, 3), (14, 1)])
    np.testing.assert_array_equal(smooth_decode(lp, 5), truth)
    np.testing.assert_array_equal(smooth_decode(lp, 1), lp.argmax(-1))


def test_decode_sequences_sorts_each_trial_by_time_and_keeps_trials_apart():
    a = np.repeat([0, 1], [5, 5])
    b = np.repeat([0, 3], [3, 4])
    lp = np.concatenate([_noisy(a, 4, [(2, 1)]), _noisy(b, 4, [], seed=2)])
    seq = np.array([0] * 10 + [1] * 7)
    time = np.concatenate([np.arange(10), np.arange(7) * 3])
    perm = np.random.default_rng(3).permutation(17)
    got = decode_sequences(lp[perm], seq[perm], time[perm], order=[0, 1, 2, 3])
    np.testing.assert_array_equal(got, np.concatenate([a, b])[perm])
