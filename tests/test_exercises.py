"""Every check accepts the reference, rejects known-wrong answers, and reports
an unattempted stub without failing."""

import numpy as np
import pytest

from lunarlab import exercises
from lunarlab.exercises import ExerciseFailed


def stub(*args):
    raise NotImplementedError


def test_discounted_return_check():
    assert exercises.check_discounted_return(exercises.reference_discounted_return)
    verdict = exercises.check_discounted_return(stub)
    assert not verdict and "not attempted" in repr(verdict)
    wrong = {
        "undiscounted": lambda r, g: float(sum(r)),
        "exponent off by one": lambda r, g: float(sum(g ** (t + 1) * x for t, x in enumerate(r))),
        "discounts from the end": lambda r, g: float(sum(g ** (len(r) - 1 - t) * x for t, x in enumerate(r))),
    }
    for name, fn in wrong.items():
        with pytest.raises(ExerciseFailed) as err:
            exercises.check_discounted_return(fn)
        message = str(err.value)
        assert "input" in message and "expected" in message and "actual" in message, name


def test_cloning_loss_check():
    import torch
    import torch.nn.functional as F

    assert exercises.check_cloning_loss(lambda logits, a: F.cross_entropy(logits, a))
    assert not exercises.check_cloning_loss(stub)
    wrong = {
        "summed, not averaged": lambda z, a: F.cross_entropy(z, a, reduction="sum"),
        "probabilities, not log": lambda z, a: -torch.softmax(z, 1)[torch.arange(len(a)), a].mean(),
        "softmax over the batch": lambda z, a: -torch.log_softmax(z, 0)[torch.arange(len(a)), a].mean(),
        "squared error on one-hot": lambda z, a: ((torch.softmax(z, 1) - F.one_hot(a, 4)) ** 2).mean(),
    }
    for name, fn in wrong.items():
        with pytest.raises(ExerciseFailed, match="expected"):
            exercises.check_cloning_loss(fn)


def test_noise_matched_check():
    import dataclasses

    assert exercises.check_noise_matched(exercises.reference_noise_matched)
    assert not exercises.check_noise_matched(stub)
    wrong = {
        "noise only": lambda c: dataclasses.replace(c, demo_noise=c.test_noise),
        "spread only": lambda c: dataclasses.replace(c, demo_spread=c.test_spread),
        "deployment made clean instead": lambda c: dataclasses.replace(
            c, test_noise=c.demo_noise, test_spread=c.demo_spread),
        "hard-coded default noise": lambda c: dataclasses.replace(c, demo_noise=0.02, demo_spread=0.05),
        "a dict": lambda c: {**dataclasses.asdict(c), "demo_noise": c.test_noise,
                             "demo_spread": c.test_spread},
        "the config unchanged": lambda c: c,
    }
    for name, fn in wrong.items():
        with pytest.raises(ExerciseFailed, match="expected"):
            exercises.check_noise_matched(fn)


def test_weighted_cloning_loss_check():
    import torch

    ref = exercises.reference_weighted_cloning_loss
    assert exercises.check_weighted_cloning_loss(ref)
    assert not exercises.check_weighted_cloning_loss(stub)

    def nll(z, a):
        return -torch.log_softmax(z, 1)[torch.arange(len(a)), a]

    wrong = {
        "weights ignored": lambda z, a, w: nll(z, a).mean(),
        "mean of weighted terms": lambda z, a, w: (w * nll(z, a)).mean(),
        "summed, not normalised": lambda z, a, w: (w * nll(z, a)).sum(),
        "weights on the logits": lambda z, a, w: nll(z * w[:, None], a).mean(),
        "probabilities, not log": lambda z, a, w: -(w * torch.softmax(z, 1)[torch.arange(len(a)), a]).sum() / w.sum(),
    }
    for name, fn in wrong.items():
        with pytest.raises(ExerciseFailed, match="expected"):
            exercises.check_weighted_cloning_loss(fn)


def test_masked_disagreement_check():
    ref = exercises.reference_masked_disagreement
    assert exercises.check_masked_disagreement(ref)
    assert not exercises.check_masked_disagreement(stub)
    from lunarlab.imitation import disagreement_over_time

    def over_all_episodes(e, s, k):
        horizon = max(len(a) for a in s)
        differ = np.zeros(horizon)
        for x, y in zip(e, s):
            differ[:len(y)] += np.asarray(x) != np.asarray(y)
        return differ / len(s)

    wrong = {
        "no mask": lambda e, s, k: disagreement_over_time(e, s),
        "mask off by one": lambda e, s, k: np.where(
            ref(e, s, 1) * 0 + np.array([sum(len(y) > t for y in s) for t in range(max(map(len, s)))]) > k,
            ref(e, s, 1), np.nan),
        "divides by all episodes": lambda e, s, k: np.where(np.isnan(ref(e, s, k)), np.nan,
                                                            over_all_episodes(e, s, k)),
        "zeros instead of NaN": lambda e, s, k: np.nan_to_num(ref(e, s, k)),
    }
    for name, fn in wrong.items():
        with pytest.raises(ExerciseFailed, match="expected"):
            exercises.check_masked_disagreement(fn)


def test_dagger_round_check():
    from lunarlab.imitation import label, visited_states, with_random_actions
    from lunarlab.rollout import run_episodes

    assert exercises.check_dagger_round(exercises.reference_dagger_round)
    assert not exercises.check_dagger_round(stub)

    def student_labels(student, expert, data, seeds, share, rng):
        eps = run_episodes(with_random_actions(student, share, rng), seeds)
        return data + label(student, visited_states(eps), [e.ret for e in eps])

    def forgets(student, expert, data, seeds, share, rng):
        eps = run_episodes(with_random_actions(student, share, rng), seeds)
        return label(expert, visited_states(eps), [e.ret for e in eps])

    def expert_flies(student, expert, data, seeds, share, rng):
        eps = run_episodes(with_random_actions(expert, share, rng), seeds)
        return data + label(expert, visited_states(eps), [e.ret for e in eps])

    def no_noise(student, expert, data, seeds, share, rng):
        eps = run_episodes(student, seeds)
        return data + label(expert, visited_states(eps), [e.ret for e in eps])

    for fn in (student_labels, forgets, expert_flies, no_noise):
        with pytest.raises(ExerciseFailed, match="expected"):
            exercises.check_dagger_round(fn)


def test_huber_check():
    import torch
    import torch.nn.functional as F

    assert exercises.check_huber(exercises.reference_huber)
    assert exercises.check_huber(lambda p, t, d=1.0: F.huber_loss(p, t, delta=d))
    assert not exercises.check_huber(stub)
    wrong = {
        "squared error": lambda p, t, d=1.0: ((p - t) ** 2).mean(),
        "half squared error": lambda p, t, d=1.0: (0.5 * (p - t) ** 2).mean(),
        "absolute error": lambda p, t, d=1.0: (p - t).abs().mean(),
        "smooth L1 (divided by delta)": lambda p, t, d=1.0: F.smooth_l1_loss(p, t, beta=d),
        "delta ignored": lambda p, t, d=1.0: F.huber_loss(p, t, delta=1.0),
        "summed": lambda p, t, d=1.0: F.huber_loss(p, t, delta=d, reduction="sum"),
    }
    for name, fn in wrong.items():
        with pytest.raises(ExerciseFailed, match="expected"):
            exercises.check_huber(fn)


def test_n_step_returns_check_and_hand_values():
    ref = exercises.reference_n_step_returns
    # hand-computed: rewards 1..5, n = 2, gamma = 0.5, ends in a landing
    R, disc, done = ref([1.0, 2.0, 3.0, 4.0, 5.0], 2, 0.5, True)
    np.testing.assert_allclose(R, [2.0, 3.5, 5.0, 6.5, 5.0])
    np.testing.assert_allclose(disc, [0.25, 0.25, 0.25, 0.25, 0.5])
    np.testing.assert_allclose(done, [0, 0, 0, 1, 1])
    assert exercises.check_n_step_returns(ref)
    assert not exercises.check_n_step_returns(stub)

    def make(bootstrap_cut_as_terminal=False, full_discount=False, done_all=False):
        def f(rewards, n, gamma, terminated):
            T = len(rewards)
            R, D, done = np.zeros(T), np.zeros(T), np.zeros(T)
            for t in range(T):
                m = min(n, T - t)
                R[t] = sum(gamma ** k * rewards[t + k] for k in range(m))
                D[t] = gamma ** (n if full_discount else m)
                ends = t + m == T
                done[t] = float(ends and (terminated or bootstrap_cut_as_terminal))
                if done_all and terminated:
                    done[t] = 1.0
            return R, D, done
        return f

    assert exercises.check_n_step_returns(make())
    for fn in (make(bootstrap_cut_as_terminal=True), make(full_discount=True), make(done_all=True),
               lambda r, n, g, d: (np.asarray(r, float), np.full(len(r), g), np.zeros(len(r)))):
        with pytest.raises(ExerciseFailed, match="expected"):
            exercises.check_n_step_returns(fn)


def test_aggregate_disagreements_check():
    ref = exercises.reference_aggregate_disagreements
    assert exercises.check_aggregate_disagreements(ref)
    assert not exercises.check_aggregate_disagreements(stub)

    def keep(S, a, Sn, an, lab, tol, which):
        labels = lab(Sn)
        mask = which(np.abs(an - labels), tol)
        return np.vstack([S, Sn[mask]]), np.concatenate([a, labels[mask]])

    wrong = {
        "every new state": lambda S, a, Sn, an, lab, tol: (np.vstack([S, Sn]), np.concatenate([a, lab(Sn)])),
        "the agreeing states": lambda *x: keep(*x, lambda d, t: d <= t),
        "learner's moves as labels": lambda S, a, Sn, an, lab, tol: (
            np.vstack([S, Sn[np.abs(an - lab(Sn)) > tol]]),
            np.concatenate([a, an[np.abs(an - lab(Sn)) > tol]])),
        "forgets old data": lambda S, a, Sn, an, lab, tol: (
            Sn[np.abs(an - lab(Sn)) > tol], lab(Sn)[np.abs(an - lab(Sn)) > tol]),
        "tolerance ignored": lambda *x: keep(*x[:5], 0.0, lambda d, t: d > t),
    }
    for name, fn in wrong.items():
        with pytest.raises(ExerciseFailed, match="expected"):
            exercises.check_aggregate_disagreements(fn)
