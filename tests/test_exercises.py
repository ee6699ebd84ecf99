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


def test_aggregate_check():
    from lunarlab.road import aggregate

    assert exercises.check_aggregate(aggregate)
    assert not exercises.check_aggregate(stub)
    wrong = {
        "learner's own moves": lambda S, a, Sn, an, lab: (np.vstack([S, Sn]), np.concatenate([a, an])),
        "forgets old data": lambda S, a, Sn, an, lab: (Sn, lab(Sn)),
        "returns nothing": lambda S, a, Sn, an, lab: None,
    }
    for name, fn in wrong.items():
        with pytest.raises(ExerciseFailed, match="expected"):
            exercises.check_aggregate(fn)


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


def test_disagreement_over_time_check():
    from lunarlab.imitation import disagreement_over_time

    assert exercises.check_disagreement_over_time(disagreement_over_time)
    assert not exercises.check_disagreement_over_time(stub)

    def over_all_episodes(expert, student):
        horizon = max(len(s) for s in student)
        differ = np.zeros(horizon)
        for e, s in zip(expert, student):
            differ[:len(s)] += np.asarray(e) != np.asarray(s)
        return differ / len(student)

    def agreement_instead(expert, student):
        return 1 - disagreement_over_time(expert, student)

    for fn in (over_all_episodes, agreement_instead):
        with pytest.raises(ExerciseFailed, match="expected"):
            exercises.check_disagreement_over_time(fn)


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
