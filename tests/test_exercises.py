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
