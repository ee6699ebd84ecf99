"""How much room is there? The lost flights that one change of the pilot's actions saves.

A pilot loses a flight (it crashes or hovers) under some condition of the
robustness suite. Was the flight lost whatever the pilot did, or was a better
flight there to be had? :func:`rescue` replays the same seed under the same
condition (the seed fixes the terrain, the shoves, the wind and the engines'
noise, so a replay is exact) with **one window** of the pilot's actions
replaced: for steps ``start`` to ``start + length - 1`` the lander fires one
fixed action, then the pilot flies on as before. It draws ``tries`` such
windows at random before the pilot's failure (lengths 1 to ``MAX_WINDOW``
steps) and flies them in turn. The flight is *saved* when one of them lands;
the windows after it are not flown.

Read the count as a lower bound on what is recoverable, with two cautions:

* a flight no window saves may still be saved by a cleverer change;
* a saved flight shows that a landing existed, not that a policy could find
  it: the window was chosen knowing the seed's future (its wind, its shove),
  which a pilot flying the world for the first time does not.

:func:`rescue_table` does this for every lost flight of a pilot on some seeds
under each condition of a suite, cached on disk by the pilot's fingerprint.

A rule is another change of actions, the same at every flight: :func:`engines_cut`
makes a pilot do nothing wherever a test of the observation holds, such as
:func:`both_flags` (both leg flags read 1) or :func:`standing_still` (and the
lander has all but stopped). :func:`engines_cut_suite` scores a pilot with a
rule of this module over a suite, cached like any agent's evaluation.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
import pandas as pd
from gymnasium.envs.box2d.lunar_lander import FPS, SCALE, VIEWPORT_H, VIEWPORT_W
from torch import nn

from .envs import N_ACTIONS, Perturbation
from .evaluate import EvalResult
from .rollout import Agent, run_episode, run_episodes, scores_of
from .workers import parallel_map

MAX_WINDOW = 30   # steps: the longest window of replaced actions (0.6 s of flight)


def with_actions(agent: Agent, start: int, actions) -> Agent:
    """``agent``, except that from step ``start`` of the episode it fires ``actions`` in turn,
    then flies on. For one episode at a time: it counts the steps it is asked about."""
    actions = [int(a) for a in actions]
    if any(not 0 <= a < N_ACTIONS for a in actions):
        raise ValueError(f"actions must be in 0..{N_ACTIONS - 1}, got {actions}")
    if start < 0:
        raise ValueError(f"start must be >= 0, got {start}")
    step = 0

    def policy(obs):
        nonlocal step
        scores = scores_of(agent, obs)
        if len(scores) != 1:
            raise ValueError("a changed pilot flies one episode at a time")
        if start <= step < start + len(actions):
            scores = np.eye(N_ACTIONS, dtype=np.float32)[[actions[step - start]]]
        step += 1
        return scores

    return policy


def with_window(agent: Agent, start: int, length: int, action: int) -> Agent:
    """``agent``, except that steps ``start`` .. ``start + length - 1`` fire ``action``."""
    if length < 0:
        raise ValueError(f"length must be >= 0, got {length}")
    return with_actions(agent, start, [action] * length)


def rescue(agent: Agent, seed: int, condition: Perturbation | None, tries: int = 64,
           rng: np.random.Generator | None = None) -> dict:
    """``agent``'s flight on ``seed`` under ``condition``, and up to ``tries`` windows of replaced
    actions, flown in turn until one lands: whether one did (and which), how many were flown,
    and the best return among them. All ``tries`` windows are drawn first, so ``rng`` moves on
    by the same amount whether the flight is saved early, late or not at all."""
    if tries < 1:
        raise ValueError(f"tries must be >= 1, got {tries}")
    rng = rng if rng is not None else np.random.default_rng(seed)
    own = run_episode(agent, seed, perturbation=condition)
    windows = [(int(rng.integers(0, max(len(own) - 1, 1))), int(rng.integers(1, MAX_WINDOW + 1)),
                int(rng.integers(N_ACTIONS))) for _ in range(tries)]      # (start, length, action)
    result = {"seed": int(seed), "outcome": own.outcome, "steps": len(own), "return": own.ret,
              "tries": tries, "tries flown": 0, "best return": own.ret, "saved by": None}
    for start, length, action in windows:
        episode = run_episode(with_window(agent, start, length, action), seed, perturbation=condition)
        result["tries flown"] += 1
        result["best return"] = max(result["best return"], episode.ret)
        if episode.outcome == "landed":
            result["saved by"] = (start, length, action)
            break
    result["saved"] = result["saved by"] is not None
    return result


def rescue_table(agent: nn.Module, seeds: Sequence[int], suite: Mapping[str, Perturbation],
                 tries: int = 64) -> pd.DataFrame:
    """One row per flight ``agent`` loses on ``seeds`` under each condition of ``suite``:
    condition, seed, outcome, steps flown, and whether one window of ``tries`` saved it.
    Cached by the agent's fingerprint, the seeds, the suite and ``tries``."""
    import dataclasses

    import lunarlab.rescue as this_module
    from .artifacts import cached, fingerprint

    seeds = [int(s) for s in seeds]

    def replay(job):          # one condition's lost flights, with that condition's own generator
        c, (name, condition) = job
        lost = [e.seed for e in run_episodes(agent, seeds, condition) if e.outcome != "landed"]
        rng = np.random.default_rng(c)
        rows = []
        for seed in lost:
            row = rescue(agent, seed, condition, tries, rng)
            row["saved by"] = list(row["saved by"] or ())
            rows.append({"condition": name, **row})
        return rows

    def build(_):
        per_condition = parallel_map(replay, list(enumerate(suite.items())))   # on both cores
        return {"rows": [row for rows in per_condition for row in rows]}

    key = {"agent": fingerprint(agent), "seeds": seeds, "tries": tries,
           "suite": {name: dataclasses.asdict(p) for name, p in suite.items()}}
    rows = cached("rescue", key, build, code=[this_module])["rows"]
    columns = ["condition", "seed", "outcome", "steps", "return", "tries", "tries flown", "best return",
               "saved by", "saved"]
    return pd.DataFrame(rows, columns=columns)


def rescue_summary(table: pd.DataFrame, suite: Sequence[str]) -> pd.DataFrame:
    """Per condition (in ``suite``'s order) and in total: lost flights, saved, not saved."""
    counts = table.groupby("condition")["saved"].agg(lost="size", saved="sum").reindex(list(suite), fill_value=0)
    counts["saved"] = counts["saved"].astype(int)
    counts["not saved"] = counts["lost"] - counts["saved"]
    counts.loc["suite"] = counts.sum()
    return counts


# ------------------------------------------------------------ a rule instead of a window

def world_velocity(obs: np.ndarray) -> np.ndarray:
    """An observation's velocity (x, y) in world units per second: the screen is 20 units wide."""
    return np.asarray(obs)[..., 2:4] * FPS / np.array([VIEWPORT_W, VIEWPORT_H]) * SCALE * 2


def both_flags(obs: np.ndarray) -> np.ndarray:
    """Whether both leg flags read 1, per observation."""
    return (obs[..., 6] == 1) & (obs[..., 7] == 1)


def standing_still(obs: np.ndarray) -> np.ndarray:
    """Both leg flags read 1, and the lander moves slower than 0.5 units/s and turns slower than 0.25 rad/s."""
    speed = np.linalg.norm(world_velocity(obs), axis=-1)
    spin = np.abs(obs[..., 5]) * FPS / 20             # the observation holds 20 x the spin / FPS
    return both_flags(obs) & (speed < 0.5) & (spin < 0.25)


def engines_cut(agent: Agent, where) -> Agent:
    """``agent``, doing nothing in the states where ``where(obs)`` holds."""
    def policy(obs):
        scores = scores_of(agent, obs)
        scores[where(obs)] = [1, 0, 0, 0]
        return scores
    return policy


def engines_cut_suite(agent: nn.Module, where, name: str, seeds: Sequence[int],
                      suite: Mapping[str, Perturbation]) -> dict[str, EvalResult]:
    """``engines_cut(agent, where)`` on ``seeds`` under each condition of ``suite``, labelled
    ``name``: returns and outcomes (no episodes), through the cached evaluation protocol of
    :mod:`lunarlab.agents`, keyed by the agent's fingerprint and the source of ``where``, a
    rule of this module."""
    from . import agents
    from .artifacts import cache_key, fingerprint

    if getattr(where, "__module__", None) != __name__:
        raise ValueError(f"{where!r} is not a rule of {__name__} (such as standing_still): "
                         "its source would not be in the cache key")
    spec = agents.AgentSpec(name.replace(" ", "-").replace(",", ""), name, "06-self-play",
                            f"a pilot with its engines cut where {where.__name__}")
    loaded = agents.LoadedAgent(spec=spec, policy=engines_cut(agent, where), cost=agents.TrainingCost(),
                                fingerprint=f"{fingerprint(agent)}-{cache_key(where.__name__, {}, [where])}")
    return dict(zip(suite, agents.evaluate_many([(loaded, seeds, p) for p in suite.values()])))
