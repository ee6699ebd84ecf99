"""Seeds kept apart, paired comparisons, confidence intervals (issue: measurement you can trust)."""

import numpy as np
import pytest

from lunarlab import envs
from lunarlab.envs import (DEV_SEEDS, EVAL_SEEDS, ROBUSTNESS_SUITE, TRAIN_SEED_LIMIT, VALIDATION_SEEDS,
                           HeldOutSeedError, Perturbation, check_training_seed, dev_seeds, eval_seeds_locked)
from lunarlab.evaluate import EvalResult, bootstrap_ci, compare, evaluate, reward_table
from lunarlab.rollout import heuristic_policy, run_episodes


def test_the_four_seed_ranges_are_disjoint():
    ranges = {"training": set(range(TRAIN_SEED_LIMIT)), "validation": set(VALIDATION_SEEDS),
              "development": set(DEV_SEEDS), "evaluation": set(EVAL_SEEDS)}
    names = list(ranges)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            assert not ranges[a] & ranges[b], f"{a} and {b} seeds overlap"
    assert len(DEV_SEEDS) >= 1000


def test_dev_seeds_are_not_training_seeds_and_are_handed_out_checked():
    with pytest.raises(ValueError, match="development seeds"):
        check_training_seed(DEV_SEEDS[0])
    assert dev_seeds(3) == list(DEV_SEEDS[:3]) and dev_seeds(2, start=10) == list(DEV_SEEDS[10:12])
    for bad in [dict(n=0), dict(n=5, start=len(DEV_SEEDS) - 2), dict(n=2, start=-1)]:
        with pytest.raises(ValueError, match="development seeds"):
            dev_seeds(**bad)


def test_locked_eval_seeds_cannot_be_flown():
    with eval_seeds_locked():
        with pytest.raises(HeldOutSeedError, match="DEV_SEEDS"):
            run_episodes(heuristic_policy, [DEV_SEEDS[0], EVAL_SEEDS[3]], max_steps=2)
        run_episodes(heuristic_policy, [DEV_SEEDS[0]], max_steps=2)   # dev seeds fly
        with eval_seeds_locked():                                      # nested locks hold
            pass
        with pytest.raises(HeldOutSeedError):
            evaluate(heuristic_policy, "heuristic")                   # the default is EVAL_SEEDS
    run_episodes(heuristic_policy, [EVAL_SEEDS[0]], max_steps=2)       # unlocked again


def test_the_robustness_suite_is_fixed_and_valid():
    assert len(ROBUSTNESS_SUITE) >= 6
    conds = list(ROBUSTNESS_SUITE.values())
    assert all(isinstance(p, Perturbation) and not p.is_default for p in conds)
    assert any(p.wind_power >= 10 and p.turbulence_power > 0 for p in conds)
    assert Perturbation(gravity=-11.5) in conds and Perturbation(push=2.0) in conds


def result(name, seeds, returns, outcomes=None, perturbation=None):
    returns = np.asarray(returns, float)
    return EvalResult(name=name, seeds=tuple(seeds), returns=returns,
                      outcomes=tuple(outcomes or ["landed"] * len(returns)), lengths=np.ones(len(returns)),
                      perturbation=Perturbation.from_any(perturbation))


def test_paired_difference_by_hand():
    a = result("a", [1, 2, 3, 4], [10, 20, 30, 40], ["landed", "crashed", "landed", "hovered"])
    b = result("b", [1, 2, 3, 4], [9, 18, 30, 36])
    c = compare(a, b)
    assert np.array_equal(c.diff, [1, 2, 0, 4]) and c.mean == pytest.approx(1.75)
    assert c.failures_a == 2 and c.failures_b == 0 and c.failures == 2
    assert c.win_rate == pytest.approx((3 + 0.5) / 4)
    lo, hi = c.ci
    assert 0 <= lo <= 1.75 <= hi <= 4 and c.ci == compare(a, b).ci     # fixed RNG seed: repeatable
    assert c.excludes_zero is (lo > 0)
    assert "a - b: +1.8" in str(c)


def test_paired_ci_is_narrower_than_either_agents_spread():
    rng = np.random.default_rng(0)
    luck = rng.normal(0, 80, 100)                 # what a seed gives both agents
    a = result("a", range(100), 250 + luck + rng.normal(0, 5, 100))
    b = result("b", range(100), 240 + luck + rng.normal(0, 5, 100))
    c = compare(a, b)
    assert c.ci[0] > 5 and c.ci[1] < 15           # the 10-point gap is resolved
    assert a.ci()[1] - a.ci()[0] > 5 * (c.ci[1] - c.ci[0])


def test_compare_refuses_different_seeds_or_conditions():
    a = result("a", [1, 2, 3], [1, 2, 3])
    with pytest.raises(ValueError, match=r"same seeds.*only in the first: \[3\], only in the second: \[4\]"):
        compare(a, result("b", [1, 2, 4], [1, 2, 3]))
    with pytest.raises(ValueError, match="different order"):
        compare(a, result("b", [3, 2, 1], [1, 2, 3]))
    with pytest.raises(ValueError, match="same conditions"):
        compare(a, result("b", [1, 2, 3], [1, 2, 3], perturbation={"gravity": -11.5}))
    with pytest.raises(ValueError, match="same conditions on both sides"):
        compare({"x": a}, {"y": a})


def test_compare_pools_a_suite_of_conditions():
    a = {"c1": result("a", [1, 2], [5, 5]), "c2": result("a", [1, 2], [0, 10], ["crashed", "landed"])}
    b = {"c1": result("b", [1, 2], [4, 4]), "c2": result("b", [1, 2], [0, 0])}
    c = compare(a, b)
    assert np.array_equal(c.diff, [1, 1, 0, 10]) and c.failures == 1 and c.n == 4


def test_bootstrap_ci_and_its_errors():
    lo, hi = bootstrap_ci(np.arange(100.0))
    assert 43 < lo < 49.5 < hi < 56
    assert bootstrap_ci([3.0, 3.0]) == (3.0, 3.0)
    with pytest.raises(ValueError, match="non-empty"):
        bootstrap_ci([])
    with pytest.raises(ValueError, match="level"):
        bootstrap_ci([1.0], level=1.5)


def test_reward_table_labels_spread_and_ci_apart():
    table = reward_table([result("a", [1, 2, 3], [10, 20, 30]), result("b", [1, 2, 3], [0, 0, 0])])
    assert list(table.columns) == ["episodes", "mean", "std (spread)", "95% CI of the mean",
                                   "landed", "crashed", "hovered"]
    assert table.loc["a", "mean"] == 20 and table.loc["a", "std (spread)"] == pytest.approx(8.2)
    assert table.loc["b", "95% CI of the mean"] == "[0.0, 0.0]"
    with pytest.raises(ValueError):
        reward_table([])


def test_evaluate_records_its_condition():
    r = evaluate(heuristic_policy, "heuristic", seeds=dev_seeds(2), perturbation={"gravity": -9.0})
    assert r.perturbation == Perturbation(gravity=-9.0) and r.seeds == tuple(DEV_SEEDS[:2])
    assert r.failures == r.crashed + r.hovered
