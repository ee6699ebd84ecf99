"""The evaluation protocol, the same for every agent in the course.

Greedy actions, one episode per held-out evaluation seed (100 of them), the
default physics unless a perturbation is asked for. The result keeps every
episode's return and outcome, so tables and figures come from one object.
"""

from __future__ import annotations

import dataclasses
from typing import Mapping, Sequence

import numpy as np

from .envs import EVAL_SEEDS, N_ACTIONS, Perturbation
from .rollout import OUTCOMES, Agent, Episode, run_episodes


@dataclasses.dataclass(frozen=True, repr=False)
class EvalResult:
    name: str
    seeds: tuple[int, ...]
    returns: np.ndarray
    outcomes: tuple[str, ...]
    lengths: np.ndarray
    episodes: tuple[Episode, ...] = dataclasses.field(default=(), repr=False)

    @property
    def n(self) -> int:
        return len(self.returns)

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns))

    @property
    def std(self) -> float:
        """Population standard deviation over the episodes."""
        return float(np.std(self.returns))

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

    def action_counts(self) -> np.ndarray:
        """How often each action was taken, over all evaluation episodes."""
        if not self.episodes:
            raise ValueError("this result keeps no episodes to count actions in")
        return np.bincount(np.concatenate([e.actions for e in self.episodes]), minlength=N_ACTIONS)

    def row(self) -> dict:
        """One row of the reward table."""
        return {"agent": self.name, "episodes": self.n, "mean": round(self.mean, 2),
                "std": round(self.std, 2), "landed": self.landed, "crashed": self.crashed,
                "hovered": self.hovered}

    def __repr__(self) -> str:
        return f"EvalResult({self})"

    def __str__(self) -> str:
        return (f"{self.name}: {self.mean:.1f} +/- {self.std:.1f} over {self.n} episodes "
                f"(landed {self.landed}, crashed {self.crashed}, hovered {self.hovered})")


def evaluate(agent: Agent, name: str = "agent", seeds: Sequence[int] = EVAL_SEEDS,
             perturbation: Perturbation | Mapping | None = None) -> EvalResult:
    """Score ``agent`` greedily, one episode per seed (the held-out seeds by default)."""
    seeds = tuple(int(s) for s in seeds)
    if len(seeds) == 0:
        raise ValueError("evaluate needs at least one episode: got an empty list of seeds")
    episodes = run_episodes(agent, seeds, perturbation=perturbation)
    return from_episodes(episodes, name)


def from_episodes(episodes: Sequence[Episode], name: str = "agent") -> EvalResult:
    if len(episodes) == 0:
        raise ValueError("an evaluation needs at least one episode")
    return EvalResult(
        name=name,
        seeds=tuple(e.seed for e in episodes),
        returns=np.array([e.ret for e in episodes]),
        outcomes=tuple(e.outcome for e in episodes),
        lengths=np.array([len(e) for e in episodes]),
        episodes=tuple(episodes),
    )
