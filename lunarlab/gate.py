"""Chapter 6's gate, measured: why "beats the champion on 55% of paired seeds" accepts nothing.

The gate of :mod:`lunarlab.selfplay` flies the candidate and the champion on
the same development seeds under the same conditions and counts the seeds the
candidate wins (a strictly higher return). :func:`gate_flights` flies a
champion and its candidates on the gate's seeds once per kind of training
condition (nominal, wind, gravity, push, each drawn from the training
distribution), cached by the networks' fingerprints, and keeps of each flight
its return, its outcome, its first leg contact and its reward parts;
:func:`gate_returns` is the returns alone. :func:`gate_diagnosis` tabulates,
per candidate and per kind, the paired wins and losses, the exact ties and
the near-ties, and the few seeds where one of the two crashed and the other
landed (a difference of more than ``big`` points); :func:`near_tie_costs`
says where the points go on the pairs that both land nearly tied.

:func:`scored` runs the evaluation protocol of :mod:`lunarlab.agents` (cached
on disk, keyed by fingerprint, seeds and condition) for any network, so a
rebuilt chapter does not fly its evaluations again.

Kept apart from :mod:`lunarlab.selfplay` on purpose: the trained agents'
cache key holds that module's source, and none of this changes how they train.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
import pandas as pd
from torch import nn

from .envs import REWARD_PARTS, ROBUSTNESS_SUITE, Perturbation, reward_parts
from .evaluate import EvalResult
from .rollout import run_episodes
from .selfplay import CONDITION_KINDS, GATE_SEEDS, draw_condition

NEAR_TIE = 5.0    # points: two landings this close differ by a little fuel or a shifted touchdown
BIG = 50.0        # points: one landed where the other crashed or hovered


def gate_conditions(kind: str, n: int = len(GATE_SEEDS)) -> list[Perturbation]:
    """``n`` conditions of ``kind`` from the training distribution, the same every call."""
    rng = np.random.default_rng(12345 + CONDITION_KINDS.index(kind))
    return [draw_condition(kind, rng) for _ in range(n)]


FLIGHT_FIELDS = ("return", "landed", "touchdown step", *REWARD_PARTS)


def gate_flights(champion: nn.Module, candidates: Sequence[nn.Module],
                 seeds: Sequence[int] = GATE_SEEDS) -> dict[str, dict[str, np.ndarray]]:
    """The champion (first) and its candidates on the gate's seeds, once per kind of
    condition; cached by fingerprints and seeds. Per kind and per field of
    :data:`FLIGHT_FIELDS`, an array (1 + candidates) x seeds: the greedy return (summed
    in step order, as :func:`lunarlab.selfplay.play` sums it), whether the flight came to
    rest, the first step a leg touched (-1: none did) and each reward part's sum."""
    import lunarlab.gate as this_module
    from . import selfplay
    from .artifacts import cached, fingerprint

    nets = [champion, *candidates]
    seeds = [int(s) for s in seeds]

    def summary(e) -> list[float]:
        touching = np.flatnonzero(e.observations[1:, 6] + e.observations[1:, 7] > 0)
        parts = reward_parts(e.observations, e.actions, e.rewards, e.terminated)
        return [sum(e.rewards.tolist(), 0.0), float(e.outcome == "landed"),
                float(touching[0] if len(touching) else -1), *(float(parts[p].sum()) for p in REWARD_PARTS)]

    def build(_):
        return {kind: [[summary(e) for e in run_episodes(net, seeds, gate_conditions(kind, len(seeds)))]
                       for net in nets] for kind in CONDITION_KINDS}

    key = {"nets": [fingerprint(n) for n in nets], "seeds": seeds}
    stored = cached("gate-flights", key, build, code=[this_module, selfplay])
    return {kind: {field: np.asarray(stored[kind], dtype=np.float64)[:, :, i] for i, field in enumerate(FLIGHT_FIELDS)}
            for kind in CONDITION_KINDS}


def gate_returns(champion: nn.Module, candidates: Sequence[nn.Module],
                 seeds: Sequence[int] = GATE_SEEDS) -> dict[str, np.ndarray]:
    """Per kind of condition, an array (1 + candidates) x seeds of greedy returns,
    the champion's first (the "return" field of :func:`gate_flights`)."""
    return {kind: f["return"] for kind, f in gate_flights(champion, candidates, seeds).items()}


def near_tie_costs(flights: Mapping[str, Mapping[str, np.ndarray]], names: Sequence[str] | None = None,
                   near: float = NEAR_TIE) -> pd.DataFrame:
    """Where the points go on the pairs that are nearly tied: per candidate, over the
    (kind, seed) pairs that both flights landed within ``near`` points of each other, the
    mean difference (candidate minus champion) of the return, of each reward part and of
    the first step a leg touched; the last row pools every candidate's pairs."""
    fields = ("return", *REWARD_PARTS, "touchdown step")
    n_cand = next(iter(flights.values()))["return"].shape[0] - 1
    names = list(names) if names is not None else [f"gen {i}" for i in range(1, n_cand + 1)]
    if len(names) != n_cand:
        raise ValueError(f"{n_cand} candidates but {len(names)} names")
    diffs = {name: {field: [] for field in fields} for name in names}
    for f in flights.values():
        for c, name in enumerate(names, start=1):
            both = (f["landed"][c] > 0) & (f["landed"][0] > 0) & (np.abs(f["return"][c] - f["return"][0]) < near)
            for field in fields:
                diffs[name][field].append(f[field][c][both] - f[field][0][both])
    diffs["all candidates"] = {field: sum((d[field] for d in diffs.values()), []) for field in fields}

    def row(d):
        d = {field: np.concatenate(v) for field, v in d.items()}
        return {"pairs": len(d["return"]), **{f: float(v.mean()) if len(v) else float("nan") for f, v in d.items()}}

    return pd.DataFrame({name: row(d) for name, d in diffs.items()}).T


def win_shares(diff: np.ndarray, near: float = NEAR_TIE) -> dict[str, float]:
    """Shares of paired seeds for one candidate (``diff``: its return minus the champion's)."""
    diff = np.asarray(diff, dtype=np.float64)
    return {"won": float(np.mean(diff > 0)), "lost": float(np.mean(diff < 0)),
            "exact ties": float(np.mean(diff == 0)), f"within {near:g}": float(np.mean(np.abs(diff) < near)),
            f"won by > {near:g}": float(np.mean(diff > near)), f"lost by > {near:g}": float(np.mean(diff < -near))}


def gate_diagnosis(returns: Mapping[str, np.ndarray], names: Sequence[str] | None = None,
                   near: float = NEAR_TIE, big: float = BIG) -> pd.DataFrame:
    """One row per (candidate, kind), plus "all kinds": win/loss/tie shares, the median and
    mean paired difference, and how many seeds each side won by more than ``big``."""
    n_cand = next(iter(returns.values())).shape[0] - 1
    names = list(names) if names is not None else [f"gen {i}" for i in range(1, n_cand + 1)]
    if len(names) != n_cand:
        raise ValueError(f"{n_cand} candidates but {len(names)} names")
    rows = []
    for c, name in enumerate(names, start=1):
        diffs = {kind: r[c] - r[0] for kind, r in returns.items()}
        diffs["all kinds"] = np.concatenate(list(diffs.values()))
        for kind, d in diffs.items():
            rows.append({"candidate": name, "kind": kind, **win_shares(d, near),
                         "median diff": float(np.median(d)), "mean diff": float(np.mean(d)),
                         f"won by > {big:g}": int(np.sum(d > big)), f"lost by > {big:g}": int(np.sum(d < -big))})
    return pd.DataFrame(rows).set_index(["candidate", "kind"])


def other_definitions(returns: Mapping[str, np.ndarray], margins: Sequence[float] = (0.0, 2.0, 5.0, 10.0),
                      names: Sequence[str] | None = None) -> pd.DataFrame:
    """Other readings of "a win" on a paired seed, for each ``margin``: a pair within the
    margin is a tie. Per candidate (all kinds pooled): the share of seeds decided, the
    score with a tie worth half a win (chess scoring), and the share of decided seeds won."""
    n_cand = next(iter(returns.values())).shape[0] - 1
    names = list(names) if names is not None else [f"gen {i}" for i in range(1, n_cand + 1)]
    rows = []
    for c, name in enumerate(names, start=1):
        d = np.concatenate([r[c] - r[0] for r in returns.values()])
        for m in margins:
            won, lost = np.mean(d > m), np.mean(d < -m)
            rows.append({"candidate": name, "tie margin": m, "decided": float(won + lost),
                         "won + half the ties": float(won + (1 - won - lost) / 2),
                         "won of decided": float(won / (won + lost)) if won + lost else float("nan"),
                         "decided seeds": int(np.sum(np.abs(d) > m))})
    return pd.DataFrame(rows).set_index(["candidate", "tie margin"])


def pooled_diffs(returns: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per kind, every candidate's paired differences to the champion, pooled."""
    return {kind: (r[1:] - r[0]).ravel() for kind, r in returns.items()}


# ------------------------------------------------------------ cached evaluations

def scored(policy: nn.Module, name: str, label: str, seeds: Sequence[int],
           suite: Mapping[str, Perturbation] = ROBUSTNESS_SUITE) -> tuple[dict[str, EvalResult], EvalResult]:
    """``policy`` under every condition of ``suite`` and under nominal physics on ``seeds``,
    through the cached evaluation protocol of :mod:`lunarlab.agents` (named ``name``,
    labelled ``label`` in tables). Registered names share their cache with chapter 8."""
    from . import agents
    from .artifacts import fingerprint

    try:
        spec = agents.spec(name)
    except ValueError:
        spec = agents.AgentSpec(name, label, "06-self-play", "a self-play variant")
    loaded = agents.LoadedAgent(spec=spec, policy=policy, fingerprint=fingerprint(policy),
                                cost=agents.TrainingCost())
    *perturbed, nominal = agents.evaluate_many([(loaded, seeds, p) for p in suite.values()] + [(loaded, seeds, None)])
    return {c: _relabel(r, label) for c, r in zip(suite, perturbed)}, _relabel(nominal, label)


def _relabel(result: EvalResult, label: str) -> EvalResult:
    import dataclasses

    return result if result.name == label else dataclasses.replace(result, name=label)
