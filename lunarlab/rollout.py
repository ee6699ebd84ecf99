"""The one loop that runs a policy in LunarLander and records what happened.

A policy ("agent") is anything that maps a batch of observations, shape
``(n, 8)``, to action scores, shape ``(n, 4)``: a torch module or a plain
function. Its greedy action is the argmax. :func:`run_episodes` steps one
environment per seed in lockstep and asks the policy for all of them at once.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
import torch
from gymnasium.envs.box2d import lunar_lander as _ll

from .envs import MAX_STEPS, N_ACTIONS, OBS_DIM, Perturbation, check_seeds_allowed, make_env

Agent = Callable[[Any], Any]

OUTCOMES = ("landed", "crashed", "hovered")


@dataclasses.dataclass
class Episode:
    """One episode: ``observations`` has one row more than ``actions`` and ``rewards``."""

    seed: int
    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: bool
    truncated: bool

    @property
    def ret(self) -> float:
        """The undiscounted return."""
        return float(np.sum(self.rewards))

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def outcome(self) -> str:
        """'landed' (came to rest, +100), 'crashed' (-100: crash or off screen) or
        'hovered' (still flying when the time limit ran out)."""
        if self.terminated:
            return "landed" if self.rewards[-1] > 0 else "crashed"
        return "hovered"


def scores_of(agent: Agent, obs: np.ndarray) -> np.ndarray:
    """Action scores of ``agent`` for an observation batch, checked for shape."""
    obs = np.asarray(obs, dtype=np.float32)
    if obs.ndim != 2 or obs.shape[1] != OBS_DIM:
        raise ValueError(f"observations must have shape (n, {OBS_DIM}), got {obs.shape}")
    if isinstance(agent, torch.nn.Module):
        with torch.no_grad():
            out = agent(torch.from_numpy(obs))
    elif callable(agent):
        out = agent(obs)
    else:
        raise TypeError(f"an agent is a torch module or a function of observations, not {type(agent).__name__}")
    out = out.detach().cpu().numpy() if isinstance(out, torch.Tensor) else np.asarray(out)
    if out.shape != (len(obs), N_ACTIONS):
        raise ValueError(
            f"the policy returned action scores of shape {out.shape} for {len(obs)} observations; "
            f"expected ({len(obs)}, {N_ACTIONS}): one score per action, the greedy action being the argmax"
        )
    return out


def greedy_actions(agent: Agent, obs: np.ndarray) -> np.ndarray:
    return scores_of(agent, obs).argmax(axis=1)


class _DiscreteFlag:
    """Stands in for the env argument of Gymnasium's heuristic (it only reads ``continuous``)."""

    class unwrapped:  # noqa: N801 - mimics env.unwrapped
        continuous = False


def heuristic_policy(obs: np.ndarray) -> np.ndarray:
    """Gymnasium's hand-written LunarLander controller, as action scores (one-hot)."""
    obs = np.asarray(obs)
    actions = [_ll.heuristic(_DiscreteFlag, row) for row in obs]
    return np.eye(N_ACTIONS, dtype=np.float32)[actions]


def random_policy(seed: int = 0) -> Agent:
    """A policy that picks uniformly random actions (its own RNG, seeded)."""
    rng = np.random.default_rng(seed)
    return lambda obs: rng.random((len(obs), N_ACTIONS))


def run_episodes(agent: Agent, seeds: Sequence[int],
                 perturbation: Perturbation | Mapping | None | Sequence[Perturbation | Mapping | None] = None,
                 epsilon: float = 0.0, rng: np.random.Generator | None = None,
                 max_steps: int = MAX_STEPS) -> list[Episode]:
    """Run one episode per seed, all in lockstep, and return them in seed order.

    ``perturbation`` is one condition for every episode, or a list (or tuple)
    of them, one per seed. ``epsilon`` > 0 replaces the greedy action by a
    uniformly random one with that probability (drawn from ``rng``). Episodes
    end when the environment terminates them or after ``max_steps`` steps
    (LunarLander's limit is 1000).
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("run_episodes needs at least one seed")
    check_seeds_allowed(seeds)
    if not 0.0 <= epsilon <= 1.0:
        raise ValueError(f"epsilon must lie in [0, 1], got {epsilon}")
    if epsilon > 0 and rng is None:
        raise ValueError("epsilon > 0 needs an rng (np.random.Generator) so that runs repeat")
    conditions = list(perturbation) if isinstance(perturbation, (list, tuple)) else [perturbation] * len(seeds)
    if len(conditions) != len(seeds):
        raise ValueError(f"need one perturbation per seed: {len(seeds)} seeds, {len(conditions)} perturbations")
    envs = [make_env(p) for p in conditions]
    obs = np.stack([env.reset(seed=s)[0] for env, s in zip(envs, seeds)])
    trace = [{"obs": [o.copy()], "act": [], "rew": [], "term": False, "trunc": False} for o in obs]
    active = list(range(len(seeds)))
    for t in range(max_steps):
        actions = greedy_actions(agent, obs[active])
        if epsilon > 0:
            explore = rng.random(len(active)) < epsilon
            actions = np.where(explore, rng.integers(N_ACTIONS, size=len(active)), actions)
        still = []
        for i, a in zip(active, actions):
            o, r, term, trunc, _ = envs[i].step(int(a))
            rec = trace[i]
            rec["obs"].append(o)
            rec["act"].append(int(a))
            rec["rew"].append(float(r))
            obs[i] = o
            if term or trunc or t == max_steps - 1:
                rec["term"], rec["trunc"] = bool(term), not term
            else:
                still.append(i)
        active = still
        if not active:
            break
    for env in envs:
        env.close()
    return [
        Episode(seed=s, observations=np.array(r["obs"], dtype=np.float32),
                actions=np.array(r["act"], dtype=np.int64), rewards=np.array(r["rew"]),
                terminated=r["term"], truncated=r["trunc"])
        for s, r in zip(seeds, trace)
    ]


def run_episode(agent: Agent, seed: int, **kwargs) -> Episode:
    """One episode; the keyword arguments are those of :func:`run_episodes`."""
    return run_episodes(agent, [seed], **kwargs)[0]
