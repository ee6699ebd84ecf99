"""The evaluation protocol, the same for every agent in the course, and how to compare agents.

Greedy actions, one episode per held-out evaluation seed (100 of them), the
default physics unless a perturbation is asked for. The result keeps every
episode's return and outcome, so tables and figures come from one object.

Two numbers are easy to confuse, so the course keeps them apart:

* the standard deviation of the returns is their *spread* ("mean ± std");
* the 95% confidence interval of the mean (:meth:`EvalResult.ci`, a bootstrap
  over episodes) says how well 100 episodes pin the mean down.

Two agents flown on the same seeds under the same conditions are compared seed
by seed with :func:`compare`: the mean of the per-seed differences and its
bootstrap 95% CI, which is much narrower than either agent's spread because
the seeds' luck (terrain, start) cancels.
"""

from __future__ import annotations

import dataclasses
from typing import Mapping, Sequence

import numpy as np

from .envs import EVAL_SEEDS, N_ACTIONS, ROBUSTNESS_SUITE, Perturbation
from .rollout import OUTCOMES, Agent, Episode, run_episodes

BOOTSTRAP_SAMPLES = 10_000
BOOTSTRAP_SEED = 0


def bootstrap_ci(values: Sequence[float], level: float = 0.95, samples: int = BOOTSTRAP_SAMPLES,
                 seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of the mean of ``values`` (fixed RNG seed)."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 1 or len(values) == 0:
        raise ValueError(f"bootstrap_ci needs a non-empty 1-d sequence of numbers, got shape {values.shape}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must lie in (0, 1), got {level}")
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, len(values), size=(samples, len(values)))].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


@dataclasses.dataclass(frozen=True, repr=False)
class EvalResult:
    name: str
    seeds: tuple[int, ...]
    returns: np.ndarray
    outcomes: tuple[str, ...]
    lengths: np.ndarray
    episodes: tuple[Episode, ...] = dataclasses.field(default=(), repr=False)
    perturbation: Perturbation = Perturbation()

    @property
    def n(self) -> int:
        return len(self.returns)

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns))

    @property
    def std(self) -> float:
        """Population standard deviation over the episodes: the spread of returns."""
        return float(np.std(self.returns))

    def ci(self, level: float = 0.95) -> tuple[float, float]:
        """Bootstrap confidence interval of the mean return (not the spread)."""
        return bootstrap_ci(self.returns, level)

    def count(self, outcome: str) -> int:
        if outcome not in OUTCOMES:
            raise ValueError(f"unknown outcome {outcome!r}: one of {OUTCOMES}")
        return sum(o == outcome for o in self.outcomes)

    @property
    def landed(self) -> int:
        return self.count("landed")

    @property
    def crashed(self) -> int:
        return self.count("crashed")

    @property
    def hovered(self) -> int:
        return self.count("hovered")

    @property
    def failures(self) -> int:
        """Episodes that did not land: crashed or hovered until the time limit."""
        return self.n - self.landed

    def action_counts(self) -> np.ndarray:
        """How often each action was taken, over all evaluation episodes."""
        if not self.episodes:
            raise ValueError("this result keeps no episodes to count actions in")
        return np.bincount(np.concatenate([e.actions for e in self.episodes]), minlength=N_ACTIONS)

    def row(self) -> dict:
        """One row of the reward table (see :func:`reward_table`)."""
        lo, hi = self.ci()
        return {"agent": self.name, "episodes": self.n, "mean": round(self.mean, 2),
                "std": round(self.std, 2), "ci_low": round(lo, 2), "ci_high": round(hi, 2),
                "landed": self.landed, "crashed": self.crashed, "hovered": self.hovered}

    def __repr__(self) -> str:
        return f"EvalResult({self})"

    def __str__(self) -> str:
        lo, hi = self.ci()
        return (f"{self.name}: {self.mean:.1f} +/- {self.std:.1f} (spread) over {self.n} episodes, "
                f"95% CI of the mean [{lo:.1f}, {hi:.1f}] "
                f"(landed {self.landed}, crashed {self.crashed}, hovered {self.hovered})")


def evaluate(agent: Agent, name: str = "agent", seeds: Sequence[int] = EVAL_SEEDS,
             perturbation: Perturbation | Mapping | None = None) -> EvalResult:
    """Score ``agent`` greedily, one episode per seed (the held-out seeds by default)."""
    seeds = tuple(int(s) for s in seeds)
    if len(seeds) == 0:
        raise ValueError("evaluate needs at least one episode: got an empty list of seeds")
    perturbation = Perturbation.from_any(perturbation)
    episodes = run_episodes(agent, seeds, perturbation=perturbation)
    return from_episodes(episodes, name, perturbation)


def from_episodes(episodes: Sequence[Episode], name: str = "agent",
                  perturbation: Perturbation | Mapping | None = None) -> EvalResult:
    if len(episodes) == 0:
        raise ValueError("an evaluation needs at least one episode")
    return EvalResult(
        name=name,
        seeds=tuple(e.seed for e in episodes),
        returns=np.array([e.ret for e in episodes]),
        outcomes=tuple(e.outcome for e in episodes),
        lengths=np.array([len(e) for e in episodes]),
        episodes=tuple(episodes),
        perturbation=Perturbation.from_any(perturbation),
    )


def evaluate_suite(agent: Agent, name: str = "agent", seeds: Sequence[int] = EVAL_SEEDS,
                   suite: Mapping[str, Perturbation] = ROBUSTNESS_SUITE) -> dict[str, EvalResult]:
    """:func:`evaluate` under every condition of ``suite`` (the robustness suite by default)."""
    return {cond: evaluate(agent, name, seeds, p) for cond, p in suite.items()}


# ------------------------------------------------------------ comparing two agents

@dataclasses.dataclass(frozen=True, repr=False)
class PairedComparison:
    """Agent ``a`` against agent ``b`` on the same episodes (seed, condition)."""

    a: str
    b: str
    diff: np.ndarray                 # per episode: a's return minus b's
    ci: tuple[float, float]          # bootstrap 95% CI of the mean difference
    failures_a: int
    failures_b: int

    @property
    def n(self) -> int:
        return len(self.diff)

    @property
    def mean(self) -> float:
        """Mean per-episode difference of returns, a minus b."""
        return float(np.mean(self.diff))

    @property
    def failures(self) -> int:
        """a's failures minus b's (negative: a fails less)."""
        return self.failures_a - self.failures_b

    @property
    def win_rate(self) -> float:
        """Share of episodes where a's return is higher (ties count half)."""
        return float(np.mean(self.diff > 0) + 0.5 * np.mean(self.diff == 0))

    @property
    def excludes_zero(self) -> bool:
        return self.ci[0] > 0 or self.ci[1] < 0

    def row(self) -> dict:
        return {"a": self.a, "b": self.b, "episodes": self.n, "mean difference": round(self.mean, 2),
                "ci_low": round(self.ci[0], 2), "ci_high": round(self.ci[1], 2),
                "failures a": self.failures_a, "failures b": self.failures_b}

    def __repr__(self) -> str:
        return f"PairedComparison({self})"

    def __str__(self) -> str:
        return (f"{self.a} - {self.b}: {self.mean:+.1f} per episode, 95% CI [{self.ci[0]:+.1f}, "
                f"{self.ci[1]:+.1f}], over {self.n} paired episodes; failures {self.failures_a} vs "
                f"{self.failures_b}")


def _as_suite(x: EvalResult | Mapping[str, EvalResult]) -> dict[str, EvalResult]:
    if isinstance(x, EvalResult):
        return {"": x}
    if isinstance(x, Mapping) and x and all(isinstance(v, EvalResult) for v in x.values()):
        return dict(x)
    raise TypeError(f"compare takes EvalResults or dicts of them (one per condition), not {type(x).__name__}")


def compare(a: EvalResult | Mapping[str, EvalResult], b: EvalResult | Mapping[str, EvalResult],
            level: float = 0.95) -> PairedComparison:
    """Paired comparison of two evaluations on the same seeds under the same conditions.

    ``a`` and ``b`` are :class:`EvalResult` s, or dicts condition -> EvalResult
    (as :func:`evaluate_suite` returns) with the same conditions: then every
    (condition, seed) pair is one paired episode. The difference is a minus b,
    per episode; its mean gets a bootstrap CI with a fixed RNG seed.
    Raises ValueError when the seeds or the conditions differ.
    """
    sa, sb = _as_suite(a), _as_suite(b)
    if list(sa) != list(sb):
        raise ValueError(f"compare needs the same conditions on both sides: {list(sa)} vs {list(sb)}")
    diffs = []
    for cond in sa:
        ra, rb = sa[cond], sb[cond]
        where = f" under {cond!r}" if cond else ""
        if ra.seeds != rb.seeds:
            only_a = sorted(set(ra.seeds) - set(rb.seeds))[:5]
            only_b = sorted(set(rb.seeds) - set(ra.seeds))[:5]
            raise ValueError(
                f"compare needs both agents on the same seeds in the same order{where}: {ra.name!r} has "
                f"{ra.n} seeds, {rb.name!r} {rb.n}; only in the first: {only_a}, only in the second: {only_b}"
                + ("" if only_a or only_b else " (same seeds, different order)"))
        if ra.perturbation != rb.perturbation:
            raise ValueError(f"compare needs the same conditions{where}: {ra.perturbation} vs {rb.perturbation}")
        diffs.append(ra.returns - rb.returns)
    diff = np.concatenate(diffs)
    first_a, first_b = next(iter(sa.values())), next(iter(sb.values()))
    return PairedComparison(a=first_a.name, b=first_b.name, diff=diff, ci=bootstrap_ci(diff, level),
                            failures_a=sum(r.failures for r in sa.values()),
                            failures_b=sum(r.failures for r in sb.values()))


def reward_table(results: Sequence[EvalResult]):
    """The reward table: one row per agent, the spread and the CI of the mean in separate,
    labelled columns (a pandas DataFrame indexed by agent)."""
    import pandas as pd

    if len(results) == 0:
        raise ValueError("reward_table needs at least one EvalResult")
    rows = []
    for r in results:
        lo, hi = r.ci()
        rows.append({"agent": r.name, "episodes": r.n, "mean": round(r.mean, 1),
                     "std (spread)": round(r.std, 1), "95% CI of the mean": f"[{lo:.1f}, {hi:.1f}]",
                     "landed": r.landed, "crashed": r.crashed, "hovered": r.hovered})
    return pd.DataFrame(rows).set_index("agent")
