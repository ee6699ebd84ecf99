"""Monte Carlo tree search over LunarLander, guided by a policy network, and
MCTS self-play: a network that learns from its own planner.

The planner (AlphaZero's PUCT, with rollouts as in the source report):

1. **select**: from the root, follow the action with the highest PUCT score
   ``Q(s, a) + c * P(s, a) * sqrt(N(s)) / (1 + N(s, a))`` until an action
   that has never been tried;
2. **expand**: restore the node's snapshot into the planner's private
   simulator, step that action, store the new node (its snapshot and the
   network's priors there);
3. **evaluate**: a rollout of ``rollout_steps`` steps with the network's
   greedy actions (and, optionally, a learned value at its end);
4. **back up**: add the edge rewards and the rollout return up the path.

After ``simulations`` rounds the real environment takes the most visited
root action. The priors are the network's softmax of ``logits / temperature``:
a cloned policy is too sure of itself (its top action often has probability
0.97 or more), and with sharp priors PUCT never tries anything else.

Many episodes are planned in lockstep, one tree per episode: each round
selects and expands in every tree, then every rollout step is one batched
network call over all trees. Between real steps the subtree under the action
taken is kept (``reuse=True``) with its root put at the real state.

Q-values are normalised to [0, 1] by the smallest and largest value seen in
the tree (MuZero's rule), so ``c_puct`` does not depend on the reward scale.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Mapping, Sequence

import numpy as np
import torch
from torch import nn

from .envs import MAX_STEPS, N_ACTIONS, Perturbation, make_env
from .nets import PolicyNet
from .progress import progress_bar
from .rollout import Agent, Episode, scores_of
from .simulator import Simulator, snapshot


@dataclasses.dataclass(frozen=True)
class MCTSConfig:
    simulations: int = 16          # simulations (tree rounds) per real step
    c_puct: float = 1.0            # exploration weight of the prior
    prior_temperature: float = 4.0  # priors = softmax(logits / temperature): softened
    rollout_steps: int = 25        # policy-guided rollout length after each expansion
    rollout_policy: str = "greedy"  # "greedy" (argmax of the network) or "sample" (its softened softmax)
    leaf_value: str = "rollout"    # "rollout": rollout return; "value": + a value net at the rollout's end
    gamma: float = 1.0             # discount inside the tree and the rollouts
    reuse: bool = True             # keep the subtree under the action taken
    root_noise: float = 0.0        # share of Dirichlet noise mixed into the root priors (self-play)
    dirichlet_alpha: float = 0.5
    solver_iterations: tuple[int, int] = (15, 5)  # Box2D's in free flight (the full 180, 60 near the ground)
    seed: int = 0                  # the simulators' own noise, and the Dirichlet draws

    def __post_init__(self):
        if int(self.simulations) < 1:
            raise ValueError(f"simulations must be at least 1, got {self.simulations}")
        if int(self.rollout_steps) < 0:
            raise ValueError(f"rollout_steps must be >= 0, got {self.rollout_steps}")
        for name in ("c_puct", "prior_temperature", "dirichlet_alpha"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.rollout_policy not in ("greedy", "sample"):
            raise ValueError(f"rollout_policy must be 'greedy' or 'sample', got {self.rollout_policy!r}")
        if self.leaf_value not in ("rollout", "value"):
            raise ValueError(f"leaf_value must be 'rollout' or 'value', got {self.leaf_value!r}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma must lie in (0, 1], got {self.gamma}")
        if len(self.solver_iterations) != 2 or min(self.solver_iterations) < 1:
            raise ValueError(f"solver_iterations are two counts >= 1, got {self.solver_iterations}")
        if not 0.0 <= self.root_noise < 1.0:
            raise ValueError(f"root_noise must lie in [0, 1), got {self.root_noise}")


# ------------------------------------------------------------ the network side

def softened_priors(logits: np.ndarray, temperature: float) -> np.ndarray:
    """Softmax of ``logits / temperature``, row by row."""
    z = np.asarray(logits, dtype=np.float64) / temperature
    z = np.exp(z - z.max(axis=1, keepdims=True))
    return z / z.sum(axis=1, keepdims=True)


def fast_scores(agent: Agent) -> Callable[[np.ndarray], np.ndarray]:
    """``agent``'s action scores as a numpy function: a plain MLP (Linear/ReLU layers)
    is run in numpy (faster than torch on the small batches of a planner), anything
    else through :func:`lunarlab.rollout.scores_of`."""
    body = agent.body if isinstance(agent, PolicyNet) else agent
    if not isinstance(body, nn.Sequential) or not all(isinstance(m, (nn.Linear, nn.ReLU)) for m in body):
        return lambda obs: scores_of(agent, obs)
    ops = [(m.weight.detach().numpy().T.astype(np.float32), m.bias.detach().numpy().astype(np.float32))
           if isinstance(m, nn.Linear) else None for m in body]       # None: a ReLU

    def scores(obs):
        h = np.asarray(obs, dtype=np.float32)
        for op in ops:
            h = h @ op[0] + op[1] if op is not None else np.maximum(h, 0.0)
        return h
    return scores


# ------------------------------------------------------------ the tree

class Node:
    """A state in the tree: its snapshot, and per action the prior, visits, value sum,
    edge reward and child (None until expanded; ``done[a]`` marks a finished episode)."""

    __slots__ = ("snap", "prior", "N", "W", "R", "children", "done")

    def __init__(self, snap, prior: np.ndarray):
        self.snap = snap
        self.prior = prior
        self.N = np.zeros(N_ACTIONS)
        self.W = np.zeros(N_ACTIONS)
        self.R = np.zeros(N_ACTIONS)
        self.children: list[Node | None] = [None] * N_ACTIONS
        self.done = [False] * N_ACTIONS

    @property
    def visits(self) -> float:
        return float(self.N.sum())

    def q(self) -> np.ndarray:
        """Mean value of each action; NaN where unvisited."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.N > 0, self.W / np.maximum(self.N, 1), np.nan)


class MinMax:
    """The smallest and largest value backed up in a tree, to normalise Q to [0, 1]."""

    def __init__(self):
        self.lo, self.hi = math.inf, -math.inf

    def update(self, value: float) -> None:
        self.lo, self.hi = min(self.lo, value), max(self.hi, value)

    def normalize(self, q: np.ndarray) -> np.ndarray:
        if self.hi > self.lo:
            return (q - self.lo) / (self.hi - self.lo)
        return np.zeros_like(q)


def puct_scores(node: Node, bounds: MinMax, c_puct: float) -> np.ndarray:
    """PUCT for each action of ``node``. An untried action takes the node's own mean
    value as its Q (so the prior alone decides between untried actions)."""
    q = node.q()
    visited = node.N > 0
    parent_q = float(np.sum(node.W) / node.visits) if node.visits else 0.0
    q = np.where(visited, q, parent_q)
    explore = c_puct * node.prior * math.sqrt(max(node.visits, 1.0)) / (1.0 + node.N)
    return bounds.normalize(q) + explore


def select(root: Node, bounds: MinMax, c_puct: float) -> list[tuple[Node, int]]:
    """The path of (node, action) pairs from the root to the first unexpanded action
    (or to an action whose episode ended, which is re-scored without stepping)."""
    path, node = [], root
    while True:
        a = int(np.argmax(puct_scores(node, bounds, c_puct)))
        path.append((node, a))
        child = node.children[a]
        if child is None:
            return path
        node = child


def backup(path: list[tuple[Node, int]], leaf_return: float, bounds: MinMax, gamma: float) -> None:
    """Add the simulated return to every edge on the path, from the leaf up:
    ``G <- R(s, a) + gamma * G`` at each edge, then ``N += 1``, ``W += G``."""
    g = leaf_return
    for node, a in reversed(path):
        g = node.R[a] + gamma * g
        node.N[a] += 1
        node.W[a] += g
        bounds.update(node.W[a] / node.N[a])


# ------------------------------------------------------------ lockstep planning

@dataclasses.dataclass
class PlannedEpisodes:
    """What :func:`plan_episodes` returns: the real episodes and, per real step,
    the root's visit counts, priors and mean values (for training and for figures)."""

    episodes: list[Episode]
    visits: list[np.ndarray]      # per episode, (steps, 4) root visit counts
    priors: list[np.ndarray]      # per episode, (steps, 4) root priors (softened)
    values: list[np.ndarray]      # per episode, (steps, 4) root mean values (NaN: unvisited)
    simulations: int              # simulations run in all (for decisions per second)


class _Tree:
    def __init__(self, seed: int, perturbation, config: MCTSConfig, real=None, obs=None):
        if real is None:
            real = make_env(perturbation)
            obs, _ = real.reset(seed=int(seed))
        self.real = real
        self.sim = Simulator(seed, perturbation, rng=np.random.default_rng([config.seed, int(seed)]),
                             iterations=config.solver_iterations)
        self.obs = obs
        self.root: Node | None = None
        self.bounds = MinMax()
        self.trace = {"obs": [obs.copy()], "act": [], "rew": [], "visits": [], "priors": [], "values": []}
        self.terminated = self.truncated = False


def plan_episodes(prior: Agent, seeds: Sequence[int], config: MCTSConfig = MCTSConfig(),
                  perturbation: Perturbation | Mapping | None = None, value: Agent | None = None,
                  max_steps: int = MAX_STEPS, progress: bool = False) -> PlannedEpisodes:
    """Fly one episode per seed, every action chosen by MCTS with ``prior`` as the
    network, all trees in lockstep (one batched network call per rollout step).

    ``value`` (an agent with one output) is needed when ``config.leaf_value == 'value'``.
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("plan_episodes needs at least one seed")
    if config.leaf_value == "value" and value is None:
        raise ValueError("leaf_value='value' needs a value network (value=...)")
    net = fast_scores(prior)
    value_fn = fast_scores(value) if value is not None else None
    trees = [_Tree(s, perturbation, config) for s in seeds]
    total = 0
    bar = progress_bar(total=max_steps, desc="planning", disable=not progress, leave=False)
    for t in range(max_steps):
        live = [tr for tr in trees if not (tr.terminated or tr.truncated)]
        if not live:
            break
        _new_roots(live, net, config)
        for _ in range(config.simulations):
            _simulate(live, net, value_fn, config)
        total += config.simulations * len(live)
        for tr in live:
            _act(tr, config, max_steps)
        bar.update(1)
    bar.close()
    episodes, visits, priors, values = [], [], [], []
    for s, tr in zip(seeds, trees):
        tr.real.close()
        tr.sim.close()
        episodes.append(Episode(seed=s, observations=np.array(tr.trace["obs"], dtype=np.float32),
                                actions=np.array(tr.trace["act"], dtype=np.int64),
                                rewards=np.array(tr.trace["rew"]), terminated=tr.terminated,
                                truncated=tr.truncated))
        visits.append(np.array(tr.trace["visits"]))
        priors.append(np.array(tr.trace["priors"]))
        values.append(np.array(tr.trace["values"]))
    return PlannedEpisodes(episodes, visits, priors, values, total)


def _new_roots(live: list[_Tree], net, config: MCTSConfig) -> None:
    """A root at the real state of each tree: the kept subtree (its snapshot set to the
    real state) or a fresh node with the network's priors (one batched call)."""
    fresh = [tr for tr in live if tr.root is None]
    if fresh:
        priors = softened_priors(net(np.stack([tr.obs for tr in fresh])), config.prior_temperature)
        for tr, p in zip(fresh, priors):
            tr.root, tr.bounds = Node(snapshot(tr.real), p), MinMax()
    for tr in live:
        tr.root.snap = snapshot(tr.real)
        if config.root_noise > 0:
            d = tr.sim.rng.dirichlet([config.dirichlet_alpha] * N_ACTIONS)
            tr.root.prior = (1 - config.root_noise) * tr.root.prior + config.root_noise * d


def _simulate(live: list[_Tree], net, value_fn, config: MCTSConfig) -> None:
    """One simulation in every tree: select and expand each, then roll all out in lockstep."""
    paths, leaves, obs, returns, alive, discount = [], [], [], [], [], []
    for tr in live:
        path = select(tr.root, tr.bounds, config.c_puct)
        node, a = path[-1]
        paths.append(path)
        if node.done[a]:                       # a finished episode: no step, no rollout
            leaves.append(None)
            obs.append(tr.obs)
            alive.append(False)
        else:
            tr.sim.restore(node.snap)
            o, r, term, trunc = tr.sim.step(a)
            node.R[a] = r
            node.done[a] = term or trunc
            leaves.append((node, a))
            obs.append(o)
            alive.append(not (term or trunc))
        returns.append(0.0)
        discount.append(1.0)
    obs = np.stack(obs)
    scores = net(obs)
    for i, tr in enumerate(live):             # the new nodes, with their priors
        if leaves[i] is not None and alive[i]:
            node, a = leaves[i]
            node.children[a] = Node(tr.sim.snapshot(), softened_priors(scores[i:i + 1], config.prior_temperature)[0])
    for _ in range(config.rollout_steps):
        idx = [i for i in range(len(live)) if alive[i]]
        if not idx:
            break
        if config.rollout_policy == "greedy":
            actions = scores[idx].argmax(axis=1)
        else:                                  # each tree draws from its own generator
            p = softened_priors(scores[idx], config.prior_temperature)
            u = np.array([[live[i].sim.rng.random()] for i in idx])
            actions = (p.cumsum(axis=1) > u).argmax(axis=1)
        for i, a in zip(idx, actions):
            o, r, term, trunc = live[i].sim.step(int(a))
            returns[i] += discount[i] * r
            discount[i] *= config.gamma
            obs[i] = o
            if term or trunc:
                alive[i] = False
        scores = net(obs)
    if value_fn is not None and config.leaf_value == "value":
        v = value_fn(obs)[:, 0]
        for i in range(len(live)):
            if alive[i]:
                returns[i] += discount[i] * float(v[i])
    for tr, path, g in zip(live, paths, returns):
        backup(path, g, tr.bounds, config.gamma)


def _act(tr: _Tree, config: MCTSConfig, max_steps: int) -> None:
    """Take the most visited root action in the real env (ties: the higher prior)."""
    root = tr.root
    a = int(np.lexsort((root.prior, root.N))[-1])
    tr.trace["visits"].append(root.N.copy())
    tr.trace["priors"].append(root.prior.copy())
    tr.trace["values"].append(root.q())
    obs, r, term, trunc, _ = tr.real.step(a)
    tr.obs = obs
    tr.trace["obs"].append(obs.copy())
    tr.trace["act"].append(a)
    tr.trace["rew"].append(float(r))
    steps = len(tr.trace["act"])
    tr.terminated = bool(term)
    tr.truncated = (not term) and (bool(trunc) or steps >= max_steps)
    child = root.children[a] if config.reuse else None
    tr.root = child                            # None: a fresh root next step
    if child is None:
        tr.bounds = MinMax()


def plan_step(prior: Agent, env, seed: int, obs: np.ndarray, config: MCTSConfig = MCTSConfig(),
              perturbation: Perturbation | Mapping | None = None, value: Agent | None = None) -> Node:
    """Plan one decision for ``env`` (a reset LunarLander of episode ``seed``, now at
    observation ``obs``) and return the root: its visits ``N``, priors and ``q()``.
    ``env`` itself is only read (snapshot), never stepped."""
    if config.leaf_value == "value" and value is None:
        raise ValueError("leaf_value='value' needs a value network (value=...)")
    net = fast_scores(prior)
    value_fn = fast_scores(value) if value is not None else None
    tree = _Tree(seed, perturbation, config, real=env, obs=np.asarray(obs))
    _new_roots([tree], net, config)
    for _ in range(config.simulations):
        _simulate([tree], net, value_fn, config)
    tree.sim.close()
    return tree.root
