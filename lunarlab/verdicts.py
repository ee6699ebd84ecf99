"""How sure a verdict is: failure rates with intervals, CI widths against the number of
flights, and comparisons made only from a report's summary numbers.

Everything here works on numbers an evaluation already produced (returns, paired
differences, failure counts); nothing flies an episode. The bootstrap is the
one of :func:`lunarlab.evaluate.bootstrap_ci`, with fixed RNG seeds, so the same
returns always give the same verdict.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np

from .evaluate import bootstrap_ci

Z95 = 1.959963984540054   # the 97.5% quantile of the standard normal


def failures_per_1000(failures: int, flights: int) -> tuple[float, float, float]:
    """Failures per 1,000 flights and its Wilson 95% interval: ``(rate, low, high)``.

    The Wilson interval stays sensible at 0 failures, where the normal
    approximation would claim a width of zero."""
    if flights < 1 or not 0 <= failures <= flights:
        raise ValueError(f"need 0 <= failures <= flights and flights >= 1, got {failures} of {flights}")
    p, n, z = failures / flights, flights, Z95
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return 1000 * p, 1000 * max(centre - half, 0.0), 1000 * min(centre + half, 1.0)


def resampled_ci_widths(values: Sequence[float], sizes: Sequence[int], resamples: int = 300,
                        bootstrap_samples: int = 1000, seed: int = 0) -> np.ndarray:
    """For each ``n`` in ``sizes``: the median width of the bootstrap 95% CI of the mean of
    ``n`` values drawn (with replacement) from ``values``, over ``resamples`` draws.
    This is what an evaluation of ``n`` episodes would typically report."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 1 or len(values) < 2:
        raise ValueError(f"need at least two values, got shape {values.shape}")
    if min(sizes) < 2:
        raise ValueError(f"every size must be at least 2, got {list(sizes)}")
    rng = np.random.default_rng(seed)
    widths = []
    for n in sizes:
        w = [np.subtract(*bootstrap_ci(values[rng.integers(0, len(values), n)], samples=bootstrap_samples)[::-1])
             for _ in range(resamples)]
        widths.append(float(np.median(w)))
    return np.array(widths)


def told_apart_share(diff: Sequence[float], n: int, resamples: int = 300, bootstrap_samples: int = 1000,
                     seed: int = 0) -> float:
    """Share of ``n``-episode evaluations (paired differences resampled from ``diff``) whose
    bootstrap 95% CI excludes 0: how often ``n`` flights would tell the two agents apart."""
    diff = np.asarray(diff, dtype=np.float64)
    rng = np.random.default_rng(seed)
    hits = 0
    for _ in range(resamples):
        lo, hi = bootstrap_ci(diff[rng.integers(0, len(diff), n)], samples=bootstrap_samples)
        hits += lo > 0 or hi < 0
    return hits / resamples


def summary_difference(mean_a: float, std_a: float, n_a: int, mean_b: float, std_b: float,
                       n_b: int) -> tuple[float, float, float]:
    """``(difference, low, high)``: a - b with the normal-approximation 95% interval of a
    difference of two independent means, all a table of mean ± std over ``n`` episodes allows."""
    se = math.sqrt(std_a ** 2 / n_a + std_b ** 2 / n_b)
    d = mean_a - mean_b
    return d, d - Z95 * se, d + Z95 * se


def paired_statistic_ci(a: Sequence[float], b: Sequence[float], statistic: Callable[[np.ndarray], float] = np.std,
                        samples: int = 10_000, seed: int = 0) -> tuple[float, float, float]:
    """``(difference, low, high)`` of ``statistic(a) - statistic(b)`` with a paired bootstrap
    95% CI (the same resampled seeds on both sides), e.g. for a difference of spreads.
    ``statistic`` takes an ``axis`` argument, like ``np.std`` or ``np.mean``."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"need two paired 1-d samples of the same length, got {a.shape} and {b.shape}")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(a), size=(samples, len(a)))
    diffs = statistic(a[idx], axis=1) - statistic(b[idx], axis=1)
    lo, hi = np.quantile(diffs, [0.025, 0.975])
    return float(statistic(a) - statistic(b)), float(lo), float(hi)


# ------------------------------------------------------------ verdicts on a report's claims

VERDICTS = ("holds", "not told apart", "does not hold", "not checked")


def on_common_seeds(a, b):
    """``a`` and ``b`` (EvalResults) cut to the seeds both were flown on, in ``a``'s order: an
    agent too costly for every seed (a planner) is compared on the seeds it flew."""
    import dataclasses

    if a.seeds == b.seeds:
        return a, b
    shared = [s for s in a.seeds if s in set(b.seeds)]
    if not shared:
        raise ValueError(f"{a.name!r} and {b.name!r} share no seed")

    def cut(r):
        where = {s: i for i, s in enumerate(r.seeds)}
        idx = [where[s] for s in shared]
        return dataclasses.replace(r, seeds=tuple(shared), returns=np.asarray(r.returns)[idx],
                                   outcomes=tuple(r.outcomes[i] for i in idx),
                                   lengths=np.asarray(r.lengths)[idx],
                                   episodes=tuple(r.episodes[i] for i in idx) if r.episodes else ())
    return cut(a), cut(b)


def paired(a, b, level: float = 0.95):
    """:func:`lunarlab.evaluate.compare` on the seeds both agents flew."""
    from .evaluate import compare

    return compare(*on_common_seeds(a, b), level)


def beats(a, b, spread: bool = False) -> tuple[str, str]:
    """Verdict on "``a`` beats ``b``" for two EvalResults on the same seeds: a higher mean
    or, with ``spread=True``, a lower standard deviation. It holds only if the paired 95%
    CI of the advantage lies above zero; "not told apart" if the CI straddles zero.
    Returns ``(verdict, the measured figure in words)``."""
    if spread:
        if hasattr(a, "seeds") and hasattr(b, "seeds"):
            a, b = on_common_seeds(a, b)
        d, lo, hi = paired_statistic_ci(b.returns, a.returns)      # std(b) - std(a)
        what = "spread lower by"
    else:
        c = paired(a, b)
        (d, (lo, hi)), what = (c.mean, c.ci), "mean higher by"
    verdict = "holds" if lo > 0 else "not told apart" if hi >= 0 else "does not hold"
    return verdict, f"{a.name} vs {b.name}: {what} {d:+.1f} (95% CI {lo:+.1f} to {hi:+.1f})"


def beats_all(a, rivals, spread: bool = False) -> tuple[str, str]:
    """``a`` beats every one of ``rivals``: the weakest of the pairwise verdicts decides."""
    if not rivals:
        raise ValueError("beats_all needs at least one rival")
    checks = [beats(a, b, spread) for b in rivals]
    return max(checks, key=lambda c: VERDICTS.index(c[0]))


def matches(a, b) -> tuple[str, str]:
    """Verdict on "``a`` matches ``b`` in mean": holds if the paired 95% CI includes zero."""
    c = paired(a, b)
    verdict = "does not hold" if c.excludes_zero else "holds"
    return verdict, f"{a.name} - {b.name}: {c.mean:+.1f} (95% CI {c.ci[0]:+.1f} to {c.ci[1]:+.1f})"


def close_to(measured: float, reported: float, tolerance: float, what: str) -> tuple[str, str]:
    """Verdict on a reported number: holds if ours lies within ``tolerance`` of it."""
    verdict = "holds" if abs(measured - reported) <= tolerance else "does not hold"
    return verdict, f"{what}: {measured:.1f} here against {reported:.1f} (tolerance {tolerance:g})"


def above(result, threshold: float, what: str = "mean") -> tuple[str, str]:
    """Verdict on "the mean return of ``result`` is above ``threshold``": its 95% CI must be."""
    lo, hi = result.ci()
    verdict = "holds" if lo > threshold else "not told apart" if hi >= threshold else "does not hold"
    return verdict, f"{result.name}: {what} {result.mean:.1f} (95% CI {lo:.1f} to {hi:.1f}) against {threshold:g}"


def robustness_bar(suite, nominal, start_suite, start_nominal, expert_suite):
    """Chapter 6's bar for an agent that refines a start, one row per test: what it requires,
    what was measured, and whether it is met. ``suite``, ``start_suite`` and ``expert_suite``
    are dicts condition -> EvalResult on the same seeds (as :func:`lunarlab.evaluate.evaluate_suite`
    returns); ``nominal`` and ``start_nominal`` EvalResults under nominal physics.

    Over the suite: at least 20 points of mean return above both the start and the expert,
    each with the paired 95% CI above 0, and at most half the expert's failures (crashed or
    hovered). Under nominal physics: a mean no lower than the start's minus 3, and at most
    one failure more than the start's. The rows are named after the results' labels."""
    import pandas as pd

    from .evaluate import compare

    def fails(s):
        return sum(r.failures for r in s.values())

    def name(s):
        return next(iter(s.values())).name

    rows = []
    for ref in (start_suite, expert_suite):
        c = compare(suite, ref)
        rows.append({"test": f"suite: {c.a} - {c.b}", "required": ">= +20, CI above 0",
                     "measured": f"{c.mean:+.1f} [{c.ci[0]:+.1f}, {c.ci[1]:+.1f}]",
                     "met": bool(c.mean >= 20 and c.ci[0] > 0)})
    allowed = fails(expert_suite) / 2
    rows.append({"test": "suite failures", "required": f"<= {int(allowed)} (half the {name(expert_suite)}'s "
                                                       f"{fails(expert_suite)})",
                 "measured": str(fails(suite)), "met": bool(fails(suite) <= allowed)})
    c = compare(nominal, start_nominal)
    rows.append({"test": f"nominal: {c.a} - {c.b}", "required": ">= -3", "measured": f"{c.mean:+.1f}",
                 "met": bool(c.mean >= -3)})
    rows.append({"test": "nominal failures", "required": f"<= {start_nominal.failures + 1}",
                 "measured": str(nominal.failures), "met": bool(nominal.failures <= start_nominal.failures + 1)})
    return pd.DataFrame(rows).set_index("test")
