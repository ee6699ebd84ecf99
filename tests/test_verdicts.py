"""Verdict statistics: failure intervals, CI widths against flights, summary comparisons."""

import numpy as np
import pytest

from lunarlab import verdicts


def test_failures_per_1000_with_a_wilson_interval():
    rate, lo, hi = verdicts.failures_per_1000(0, 1000)
    assert rate == 0 and lo == pytest.approx(0, abs=1e-9) and 3.0 < hi < 4.5         # the rule of three: about 3.7 per 1000
    rate, lo, hi = verdicts.failures_per_1000(50, 1000)
    assert rate == 50 and 37 < lo < 50 < hi < 66
    with pytest.raises(ValueError, match="failures <= flights"):
        verdicts.failures_per_1000(5, 3)


def test_ci_width_shrinks_like_one_over_root_n():
    values = np.random.default_rng(1).normal(200, 80, 100)
    w = verdicts.resampled_ci_widths(values, [5, 20, 80], resamples=60, bootstrap_samples=400)
    assert w[0] > w[1] > w[2]
    assert w[1] / w[2] == pytest.approx(2.0, rel=0.25)         # four times the flights, half the width
    assert w[2] == pytest.approx(2 * 1.96 * 80 / np.sqrt(80), rel=0.25)


def test_told_apart_share_grows_with_flights():
    diff = np.random.default_rng(2).normal(10, 40, 100)
    few = verdicts.told_apart_share(diff, 5, resamples=80, bootstrap_samples=400)
    many = verdicts.told_apart_share(diff, 100, resamples=80, bootstrap_samples=400)
    assert few < 0.3 < many
    assert verdicts.told_apart_share(np.zeros(50) + 5.0, 10, resamples=10, bootstrap_samples=100) == 1.0


def test_summary_difference_matches_the_textbook_formula():
    d, lo, hi = verdicts.summary_difference(260.92, 34.09, 20, 246.09, 83.56, 20)
    assert d == pytest.approx(14.83)
    assert hi - d == pytest.approx(1.96 * np.sqrt(34.09 ** 2 / 20 + 83.56 ** 2 / 20), rel=1e-3)
    assert lo < 0 < hi


def test_paired_statistic_ci_of_a_spread_difference():
    rng = np.random.default_rng(3)
    a, b = rng.normal(0, 10, 200), rng.normal(0, 30, 200)
    d, lo, hi = verdicts.paired_statistic_ci(a, b, samples=2000)
    assert lo < d < hi < 0
    with pytest.raises(ValueError, match="same length"):
        verdicts.paired_statistic_ci(a, b[:10])


def _result(name, returns, outcomes=None, perturbation=None):
    from lunarlab.envs import Perturbation
    from lunarlab.evaluate import EvalResult

    returns = np.asarray(returns, dtype=float)
    return EvalResult(name=name, seeds=tuple(range(len(returns))), returns=returns,
                      outcomes=tuple(outcomes or ["landed"] * len(returns)), lengths=np.full(len(returns), 200),
                      perturbation=Perturbation.from_any(perturbation))


def test_verdicts_on_claims_need_a_ci_that_excludes_zero():
    rng = np.random.default_rng(4)
    base = rng.normal(250, 40, 100)
    strong, weak, same = _result("strong", base + 20), _result("weak", base), _result("same", base + rng.normal(0, 1, 100))
    assert verdicts.beats(strong, weak)[0] == "holds"
    assert verdicts.beats(weak, strong)[0] == "does not hold"
    assert verdicts.beats(same, weak)[0] == "not told apart"
    assert verdicts.matches(same, weak)[0] == "holds" and verdicts.matches(strong, weak)[0] == "does not hold"
    assert verdicts.beats_all(strong, [weak, same])[0] == "holds"
    assert verdicts.beats_all(same, [weak, strong])[0] == "does not hold"   # the weakest link decides
    steady = _result("steady", 250 + rng.normal(0, 5, 100))
    assert verdicts.beats(steady, weak, spread=True)[0] == "holds"
    assert verdicts.beats(weak, steady, spread=True)[0] == "does not hold"
    assert "mean higher by +20.0" in verdicts.beats(strong, weak)[1]
    with pytest.raises(ValueError, match="at least one rival"):
        verdicts.beats_all(strong, [])


def test_above_and_close_to():
    r = _result("r", np.random.default_rng(5).normal(280, 20, 100))
    assert verdicts.above(r, 200)[0] == "holds" and verdicts.above(r, 300)[0] == "does not hold"
    assert verdicts.above(r, r.mean)[0] == "not told apart"
    assert verdicts.close_to(93.0, 93.9, 2.0, "match")[0] == "holds"
    assert verdicts.close_to(72.4, 93.9, 2.0, "match")[0] == "does not hold"


def test_agents_flown_on_fewer_seeds_are_compared_on_the_shared_ones():
    import dataclasses

    rng = np.random.default_rng(6)
    full = _result("full", rng.normal(250, 30, 100))
    few = dataclasses.replace(_result("few", full.returns[:20] + 10), seeds=full.seeds[:20])
    a, b = verdicts.on_common_seeds(few, full)
    assert a.seeds == b.seeds == full.seeds[:20] and np.allclose(a.returns - b.returns, 10)
    assert verdicts.paired(few, full).n == 20 and verdicts.beats(few, full)[0] == "holds"
    assert verdicts.beats(few, full, spread=True)[0] == "not told apart"
    with pytest.raises(ValueError, match="share no seed"):
        verdicts.on_common_seeds(few, dataclasses.replace(full, seeds=tuple(range(500, 600))))


def test_robustness_bar_reads_each_test_from_the_evaluations():
    from lunarlab.envs import ROBUSTNESS_SUITE

    def result(name, returns, crashes=0, condition=None):
        outcomes = ["crashed"] * crashes + ["landed"] * (len(returns) - crashes)
        return _result(name, returns, outcomes, ROBUSTNESS_SUITE.get(condition))

    rng = np.random.default_rng(0)
    base = rng.normal(200, 30, size=(len(ROBUSTNESS_SUITE), 40))

    def suite(name, shift, crashes):
        return {c: result(name, base[i] + shift, crashes, c) for i, c in enumerate(ROBUSTNESS_SUITE)}

    nominal = rng.normal(280, 10, size=40)
    start, expert = suite("start", 0.0, 4), suite("expert", -10.0, 6)      # 36 expert failures: 18 allowed
    good = verdicts.robustness_bar(suite("agent", 25.0, 3), result("agent", nominal - 1.0),
                                   start, result("start", nominal), expert)
    assert list(good.index) == ["suite: agent - start", "suite: agent - expert", "suite failures",
                                "nominal: agent - start", "nominal failures"]
    assert good["met"].all() and good.loc["suite failures", "measured"] == "18"
    assert good.loc["suite failures", "required"] == "<= 18 (half the expert's 36)"

    short = verdicts.robustness_bar(suite("agent", 15.0, 4), result("agent", nominal - 4.0, crashes=2),
                                    start, result("start", nominal), expert)
    # +15 against the start (+25 against the expert), 24 failures, 4 points and 2 failures lost in nominal physics
    assert short["met"].tolist() == [False, True, False, False, False]
    assert short.loc["suite: agent - start", "measured"] == "+15.0 [+15.0, +15.0]"
