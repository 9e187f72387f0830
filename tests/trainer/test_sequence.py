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


def _path_score(lp, labels, stay):
    """The decoder's objective for one labelling: log-probabilities plus log(stay) / log(1 - stay) moves."""
    s = lp[np.arange(len(labels)), labels].sum()
    for a, b in zip(labels[:-1], labels[1:]):
        s += np.log(stay[a]) if a == b else np.log1p(-stay[a])
    return s


def test_the_duration_decode_is_the_best_ordered_path_under_its_transition_costs():
    from trainer.sequence import stay_probabilities

    rng = np.random.default_rng(4)
    stay = stay_probabilities(np.array([8.0, 1.5, 20.0, 3.0]))
    for trial in range(5):
        lp = log_softmax(rng.normal(0, 1.5, (14, 4)))
        got = ordered_decode(lp, [1, 3, 0], stay)
        rank = {1: 0, 3: 1, 0: 2}
        assert set(got) <= {0, 1, 3} and (np.diff([rank[g] for g in got]) >= 0).all()
        best = max(_path_score(lp, np.array([1] * a + [3] * (b - a) + [0] * (14 - b)), stay)
                   for a in range(15) for b in range(a, 15))
        assert np.isclose(_path_score(lp, got, stay), best), trial


def test_durations_keep_a_short_sub_motion_short():
    from trainer.sequence import stay_probabilities

    truth = np.repeat([0, 1, 3], [12, 12, 4])           # the entry is 4 frames
    z = np.zeros((28, 4))
    z[np.arange(28), truth] = 1.0
    z[12:24, 3] += 0.9                                  # somersault frames that look a little like the entry
    z[12:18, 3] += 0.2                                  # ... the first of them a little more
    lp = log_softmax(z)
    plain = ordered_decode(lp, [0, 1, 2, 3])
    assert (plain == 3).sum() > 4                       # without durations the entry eats into the somersault
    timed = ordered_decode(lp, [0, 1, 2, 3], stay_probabilities(np.array([12.0, 12.0, 5.0, 4.0])))
    np.testing.assert_array_equal(timed, truth)


def test_mean_run_lengths_and_the_prior_correction():
    from trainer.sequence import mean_run_lengths

    labels = np.array([0, 0, 0, 1, 1, -1, 0, 0, 0, 0, 0, 2])
    seq = np.array([0] * 6 + [1] * 6)
    np.testing.assert_allclose(mean_run_lengths(labels, seq, 4, step=0.5), [8.0, 4.0, 2.0, np.nan])
    # a classifier that favours the frequent class 0 by 1 nat everywhere: the frequencies' log removes the bias
    truth = np.repeat([0, 1], [6, 6])
    z = np.where(np.arange(2) == truth[:, None], 0.6, 0.0)
    z[:, 0] += 1.0
    lp = log_softmax(z)
    assert (decode_sequences(lp, np.zeros(12), np.arange(12), order=[0, 1]) == 0).all()
    got = decode_sequences(lp, np.zeros(12), np.arange(12), order=[0, 1], log_prior=np.log([0.73, 0.27]))
    np.testing.assert_array_equal(got, truth)


def test_required_sub_motions_appear_and_the_path_is_the_best_that_holds_them():
    from trainer.sequence import stay_probabilities

    rng = np.random.default_rng(5)
    stay = stay_probabilities(np.array([6.0, 6.0, 4.0, 3.0]))
    for trial in range(4):
        lp = log_softmax(rng.normal(0, 1.5, (12, 4)))
        lp[:, 1] -= 3.0                                   # the classifier hardly ever says "somersault"
        got = ordered_decode(lp, [0, 1, 2, 3], stay, required=[0, 1, 3])
        assert {0, 1, 3} <= set(got) and (np.diff(got) >= 0).all()
        best = -np.inf
        for a in range(1, 12):                            # take-off [0, a), somersault [a, b), twist [b, c), entry [c, 12)
            for b in range(a + 1, 12):
                for c in range(b, 12):
                    lab = np.array([0] * a + [1] * (b - a) + [2] * (c - b) + [3] * (12 - c))
                    best = max(best, _path_score(lp, lab, stay))
        assert np.isclose(_path_score(lp, got, stay), best), trial
    assert set(ordered_decode(lp[:2], [0, 1, 2, 3], required=[0, 1, 3])) <= {0, 1, 2, 3}   # too short: no error
