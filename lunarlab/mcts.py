"""Monte Carlo tree search over LunarLander, guided by a policy network, and
MCTS self-play: a network that learns from its own planner.

The planner (AlphaZero's PUCT, with rollouts as in the source report):

1. **select**: restore the real state into the planner's private simulator;
   from the root, step the action with the highest PUCT score
   ``Q(s, a) + c * P(s, a) * sqrt(N(s)) / (1 + N(s, a))`` until an action
   that has never been tried (or the episode ends);
2. **expand**: store a new node there, with the network's priors;
3. **evaluate**: a rollout of ``rollout_steps`` steps with the network's
   greedy actions (and, optionally, a learned value at its end);
4. **back up**: add this simulation's rewards and rollout return up the path.

The tree is open-loop: a node is an action sequence from the real state, and
every simulation steps it again from there, with fresh engine noise. So a
subtree kept for the next real step stays true to the real world. (A tree
that stored each node's simulated state instead drifted away from the real
lander over a few reused steps, and crashed it.)

After ``simulations`` rounds the real environment takes the most visited
root action. The priors are the network's softmax of ``logits / temperature``:
a cloned policy is too sure of itself (its top action often has probability
0.97 or more), and with sharp priors PUCT never tries anything else.

With ``repeat = k`` every action is held for k steps, in the tree (an edge is
k physics steps, its reward their discounted sum) and in the real world (the
search runs once per k steps; each held step records the visits of the
decision that chose it). The same simulations then look k times further
ahead in time for about the same work per step of flight: a search every k
steps, each of its simulations k times as long.

Many episodes are planned in lockstep, one tree per episode: each round
selects and expands in every tree, then every rollout step is one batched
network call over all trees. Between real steps the subtree under the action
taken is kept (``reuse=True``) with its root put at the real state.

Q-values are normalised to [0, 1] by the smallest and largest value seen in
the tree (MuZero's rule), so ``c_puct`` does not depend on the reward scale.

With ``search_in_contact=False`` a step where a leg touches the ground is not
searched: the prior's greedy action is taken, since the planner's copy of the
world is least exact after contact.

With ``override_margin = m > 0`` the real step keeps the prior's greedy action
unless search values its own choice more than m above it: search overrides a
strong prior only on clear evidence.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from typing import Callable, Mapping, Sequence

import numpy as np
import torch
from torch import nn

from .envs import (MAX_STEPS, N_ACTIONS, Perturbation, check_seeds_allowed, check_training_seed, make_env,
                   training_seeds)
from .nets import PolicyNet
from .progress import progress_bar
from .rollout import Agent, Episode, scores_of
from .simulator import Simulator, snapshot
from .workers import cpu_seconds, default_workers, parallel_map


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
    search_in_contact: bool = True  # False: while a leg touches, the prior's greedy action, no search
    fly_prior: float = 0.0         # chance that the real step takes the prior's greedy action (search labels it)
    repeat: int = 1                # each action is held for this many steps, in the tree and in the real world
    override_margin: float = 0.0   # > 0: search overrides the prior's greedy action only if its Q is this much higher

    def __post_init__(self):
        if int(self.simulations) < 1:
            raise ValueError(f"simulations must be at least 1, got {self.simulations}")
        if int(self.repeat) < 1:
            raise ValueError(f"repeat must be at least 1, got {self.repeat}")
        if int(self.rollout_steps) < 0:
            raise ValueError(f"rollout_steps must be >= 0, got {self.rollout_steps}")
        if not self.override_margin >= 0:
            raise ValueError(f"override_margin must be >= 0, got {self.override_margin}")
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
        if not 0.0 <= self.fly_prior <= 1.0:
            raise ValueError(f"fly_prior must lie in [0, 1], got {self.fly_prior}")


# ------------------------------------------------------------ the network side

def softened_priors(logits: np.ndarray, temperature: float) -> np.ndarray:
    """Softmax of ``logits / temperature``, row by row."""
    z = np.asarray(logits, dtype=np.float64) / temperature
    z = np.exp(z - z.max(axis=1, keepdims=True))
    return z / z.sum(axis=1, keepdims=True)


def fast_scores(agent: Agent) -> Callable[[np.ndarray], np.ndarray]:
    """``agent``'s action scores as a numpy function: a plain MLP (Linear/ReLU layers)
    is run in numpy (faster than torch on the small batches of a planner), anything
    else through :func:`lunarlab.rollout.scores_of`.

    Each row is its own vector-matrix product, so a row's scores are the same bits
    whichever other rows share the call. (One matrix product over the batch sums in
    an order that depends on the batch size, and a chaotic flight amplifies the last
    bit: the same episode then came out differently in a batch of 300 and of 700.)"""
    body = agent.body if isinstance(agent, PolicyNet) else agent
    if not isinstance(body, nn.Sequential) or not all(isinstance(m, (nn.Linear, nn.ReLU)) for m in body):
        return lambda obs: scores_of(agent, obs)
    ops = [(m.weight.detach().numpy().T.astype(np.float32), m.bias.detach().numpy().astype(np.float32))
           if isinstance(m, nn.Linear) else None for m in body]       # None: a ReLU

    def scores(obs):
        h = np.asarray(obs, dtype=np.float32)
        for op in ops:
            h = np.matmul(h[:, None, :], op[0])[:, 0] + op[1] if op is not None else np.maximum(h, 0.0)
        return h
    return scores


# ------------------------------------------------------------ the tree

class Node:
    """A node of the tree (an action sequence from the root): per action the prior,
    visits, value sum and child (None until expanded)."""

    __slots__ = ("prior", "N", "W", "children")

    def __init__(self, prior: np.ndarray | None):
        self.prior = prior
        self.N = np.zeros(N_ACTIONS)
        self.W = np.zeros(N_ACTIONS)
        self.children: list[Node | None] = [None] * N_ACTIONS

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

    def normalize(self, q):
        """``q`` (a value or an array of them) on [0, 1]; 0 while every value seen is the same."""
        if self.hi > self.lo:
            return (q - self.lo) / (self.hi - self.lo)
        return q * 0.0


def puct_scores(node: Node, bounds: MinMax, c_puct: float) -> np.ndarray:
    """PUCT for each action of ``node``. An untried action takes the node's own mean
    value as its Q (so the prior alone decides between untried actions).

    Written over Python floats, action by action: with four actions, numpy's
    per-call overhead was most of a planner's time."""
    n, w, p = node.N.tolist(), node.W.tolist(), node.prior.tolist()
    visits = sum(n)
    parent_q = sum(w) / visits if visits else 0.0
    sqrt_visits = math.sqrt(max(visits, 1.0))
    return np.array([bounds.normalize(wa / na if na > 0 else parent_q) + c_puct * pa * sqrt_visits / (1.0 + na)
                     for na, wa, pa in zip(n, w, p)])


def select(root: Node, sim: Simulator, bounds: MinMax, c_puct: float, repeat: int = 1, gamma: float = 1.0):
    """Step the simulator from the root along the highest PUCT scores to the first
    untried action, or until the episode ends; each action is held for ``repeat``
    steps, and an edge's reward is their discounted sum. Returns the path of (node,
    action) pairs, the rewards met on it, the last observation and whether the episode ended."""
    path, rewards, node = [], [], root
    while True:
        a = int(np.argmax(puct_scores(node, bounds, c_puct)))
        r_edge, discount = 0.0, 1.0
        for _ in range(repeat):
            obs, r, terminated, truncated = sim.step(a)
            r_edge += discount * r
            discount *= gamma
            if terminated or truncated:
                break
        path.append((node, a))
        rewards.append(r_edge)
        child = node.children[a]
        if terminated or truncated or child is None:
            return path, rewards, obs, terminated or truncated
        node = child


def backup(path: list[tuple[Node, int]], rewards: Sequence[float], leaf_return: float,
           bounds: MinMax, gamma: float) -> None:
    """Add the simulated return to every edge on the path, from the leaf up:
    ``G <- r + gamma * G`` at each edge (r: the reward met there in this
    simulation), then ``N += 1``, ``W += G``."""
    g = leaf_return
    for (node, a), r in zip(reversed(path), reversed(rewards)):
        g = r + gamma * g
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
    simulated_steps: int = 0      # steps taken inside the planner's copies (tree paths and rollouts)
    decisions: int = 0            # actions chosen (each held for config.repeat steps when searched)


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
        self.root_snap = None
        self.bounds = MinMax()
        self.greedy = 0             # the prior's own choice at the real state (set with each new root)
        self.coin = np.random.default_rng([config.seed, int(seed), 1])   # who flies a step (fly_prior)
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
    check_seeds_allowed(seeds)
    if config.leaf_value == "value" and value is None:
        raise ValueError("leaf_value='value' needs a value network (value=...)")
    net = fast_scores(prior)
    value_fn = fast_scores(value) if value is not None else None
    trees = [_Tree(s, perturbation, config) for s in seeds]
    total = decisions = 0
    bar = progress_bar(total=max_steps, desc="planning", disable=not progress, leave=False)
    for t in range(max_steps):
        live = [tr for tr in trees if not (tr.terminated or tr.truncated)]
        if not live:
            break
        searched = _new_roots(live, net, config)
        for _ in range(config.simulations if searched else 0):
            _simulate(searched, net, value_fn, config)
        total += config.simulations * len(searched)
        decisions += len(live)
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
    return PlannedEpisodes(episodes, visits, priors, values, total, sum(tr.sim.simulated for tr in trees),
                           decisions)


def _touching(tr: _Tree) -> bool:
    """Whether a leg of the real lander touches the ground (observation entries 6 and 7)."""
    return bool(tr.obs[6] > 0.5 or tr.obs[7] > 0.5)


def _new_roots(live: list[_Tree], net, config: MCTSConfig) -> list[_Tree]:
    """A root at the real state of each tree: the kept subtree or a fresh node, and
    the network's priors at the real state (one batched call). Returns the trees to
    search; the others (a leg down, with ``search_in_contact=False``) get a fresh root
    without visits, so that the real step takes the prior's greedy action."""
    priors = softened_priors(net(np.stack([tr.obs for tr in live])), config.prior_temperature)
    searched = []
    for tr, p in zip(live, priors):
        tr.greedy = int(np.argmax(p))
        if not config.search_in_contact and _touching(tr):
            tr.root = Node(p)
            continue
        if tr.root is None:
            tr.root = Node(p)
        tr.bounds = MinMax()        # Q normalised by this step's backups only, kept subtree or not
        tr.root.prior = p
        tr.root_snap = snapshot(tr.real)
        if config.root_noise > 0:
            d = tr.sim.rng.dirichlet([config.dirichlet_alpha] * N_ACTIONS)
            tr.root.prior = (1 - config.root_noise) * tr.root.prior + config.root_noise * d
        searched.append(tr)
    return searched


def _simulate(live: list[_Tree], net, value_fn, config: MCTSConfig) -> None:
    """One simulation in every tree: select and expand each, then roll all out in lockstep."""
    paths, rewards, obs, alive = [], [], [], []
    for tr in live:
        tr.sim.restore(tr.root_snap)
        path, rs, o, ended = select(tr.root, tr.sim, tr.bounds, config.c_puct, config.repeat, config.gamma)
        paths.append(path)
        rewards.append(rs)
        obs.append(o)
        alive.append(not ended)
    returns, discount = [0.0] * len(live), [1.0] * len(live)
    obs = np.stack(obs)
    scores = net(obs)
    for i, (path, rs) in enumerate(zip(paths, rewards)):   # the new nodes, with their priors
        node, a = path[-1]
        if alive[i] and node.children[a] is None:
            node.children[a] = Node(softened_priors(scores[i:i + 1], config.prior_temperature)[0])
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
    for tr, path, rs, g in zip(live, paths, rewards, returns):
        backup(path, rs, g, tr.bounds, config.gamma ** config.repeat)


def _act(tr: _Tree, config: MCTSConfig, max_steps: int) -> None:
    """Take the most visited root action in the real env (ties: the higher prior), unless it is
    not the prior's greedy action and its mean value beats the greedy action's (if visited) by no more
    than ``config.override_margin``; or, with
    chance ``config.fly_prior``, the prior's greedy action: the network flies and search
    only labels the states it visits, as DAgger's expert does (the visits are recorded
    either way). A searched action is held for ``config.repeat`` steps; a step left to the
    prior (a leg down, with ``search_in_contact=False``) is one step, as the prior decides
    every step."""
    root = tr.root
    a = int(np.lexsort((root.prior, root.N))[-1])
    if config.override_margin > 0 and a != tr.greedy and root.N[tr.greedy] > 0:
        q = root.q()
        if not q[a] - q[tr.greedy] > config.override_margin:     # no clear evidence against the prior
            a = tr.greedy
    if config.fly_prior > 0 and (config.fly_prior >= 1 or tr.coin.random() < config.fly_prior):
        a = tr.greedy
    for _ in range(config.repeat if root.N.sum() > 0 else 1):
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
        if tr.terminated or tr.truncated:
            break
    tr.root = root.children[a] if config.reuse else None     # None: a fresh root next step


def plan_parallel(prior: Agent, seeds: Sequence[int], config: MCTSConfig = MCTSConfig(),
                  perturbation: Perturbation | Mapping | None = None, value: Agent | None = None,
                  workers: int | None = None) -> PlannedEpisodes:
    """:func:`plan_episodes` with the seeds dealt over ``workers`` processes (default: one per
    core this process may use, at most 2). Every tree draws from its own generators, so each
    episode comes out the same however the seeds are split."""
    seeds = [int(s) for s in seeds]
    workers = default_workers() if workers is None else int(workers)
    workers = max(1, min(workers, len(seeds) // 4))     # not worth a process for a few seeds
    if workers == 1:
        return plan_episodes(prior, seeds, config, perturbation, value=value)
    check_seeds_allowed(seeds)
    chunks = [seeds[i::workers] for i in range(workers)]
    parts = parallel_map(lambda c: plan_episodes(prior, c, config, perturbation, value=value), chunks, workers)
    where = {s: (k, i) for k, c in enumerate(chunks) for i, s in enumerate(c)}
    pick = lambda field: [getattr(parts[where[s][0]], field)[where[s][1]] for s in seeds]
    return PlannedEpisodes(pick("episodes"), pick("visits"), pick("priors"), pick("values"),
                           sum(p.simulations for p in parts), sum(p.simulated_steps for p in parts),
                           sum(p.decisions for p in parts))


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
    searched = _new_roots([tree], net, config)
    for _ in range(config.simulations if searched else 0):
        _simulate(searched, net, value_fn, config)
    tree.sim.close()
    return tree.root


# ------------------------------------------------------------ the value head

def returns_to_go(rewards: Sequence[float], gamma: float) -> np.ndarray:
    """``G_t = r_t + gamma * G_{t+1}`` for every step of one episode (``G`` after its end: 0)."""
    out, g = np.zeros(len(rewards)), 0.0
    for t in range(len(rewards) - 1, -1, -1):
        g = rewards[t] + gamma * g
        out[t] = g
    return out


VALUE_SCALE = 100.0     # the value net learns returns / 100 (returns span about -300..300)


def fit_value(obs: np.ndarray, targets: np.ndarray, steps: int = 3000, batch_size: int = 256,
              lr: float = 1e-3, seed: int = 0, start: PolicyNet | None = None) -> PolicyNet:
    """A value network (8 -> 128 -> 128 -> 1) regressed on ``targets`` (returns-to-go) by mean
    squared error, from ``start``'s weights if given. Its output is in return units."""
    x = torch.as_tensor(np.asarray(obs), dtype=torch.float32)
    y = torch.as_tensor(np.asarray(targets), dtype=torch.float32)[:, None] / VALUE_SCALE
    if len(x) != len(y) or len(x) == 0:
        raise ValueError(f"need as many targets as observations (and some): {len(x)} vs {len(y)}")
    generator = torch.Generator().manual_seed(seed)
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        net = PolicyNet(n_actions=1)
    if start is not None:
        net.load_state_dict(start.state_dict())
        with torch.no_grad():       # back to the scaled units it trains in
            net.body[-1].weight.div_(VALUE_SCALE)
            net.body[-1].bias.div_(VALUE_SCALE)
    optimizer = torch.optim.Adam(net.parameters(), lr=lr)
    for _ in range(steps):
        idx = torch.randint(len(x), (batch_size,), generator=generator)
        loss = ((net(x[idx]) - y[idx]) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        net.body[-1].weight.mul_(VALUE_SCALE)
        net.body[-1].bias.mul_(VALUE_SCALE)
    return net.eval()


def prior_value(prior: Agent, gamma: float = 0.99, episodes: int = 200,
                seed_offset: int = 90_000) -> tuple[PolicyNet, dict]:
    """The prior's own value, learned from its own flights: ``episodes`` greedy episodes of
    ``prior`` on training seeds, their discounted returns-to-go, and :func:`fit_value`.
    No expert is involved. Cached (key: the prior's weights, gamma, the seeds, the code).
    Returns the value network and {"states", "r2", "mean_return", "cpu_seconds"}."""
    import lunarlab.mcts as this_module
    from .artifacts import cached, fingerprint
    from .rollout import run_episodes

    seeds = training_seeds(episodes, seed_offset)

    def build(_):
        start = cpu_seconds()
        flown = run_episodes(prior, seeds)
        obs = np.concatenate([e.observations[:-1] for e in flown])
        g = np.concatenate([returns_to_go(e.rewards, gamma) for e in flown])
        net = fit_value(obs, g)
        with torch.no_grad():
            pred = net(torch.as_tensor(obs))[:, 0].numpy()
        r2 = 1.0 - float(np.mean((pred - g) ** 2) / np.var(g))
        return {"state_dict": net.state_dict(), "states": len(obs), "r2": r2,
                "mean_return": float(np.mean([e.ret for e in flown])), "cpu_seconds": cpu_seconds() - start}

    key = {"prior": fingerprint(prior), "gamma": gamma, "seeds": [seeds[0], len(seeds)]}
    art = cached("mcts-value", key, build, code=[this_module])
    net = PolicyNet(n_actions=1)
    net.load_state_dict(art["state_dict"])
    return net.eval(), {k: art[k] for k in ("states", "r2", "mean_return", "cpu_seconds")}


# ------------------------------------------------------------ the priors and cached planner evaluations

WEAK_PRIOR_RANGE = (50.0, 150.0)


def weak_prior(expert: nn.Module, candidates: int = 10) -> tuple[PolicyNet, dict]:
    """The weak prior, by a rule fixed before any planner was run: behavioral cloning
    from ONE expert demonstration (chapter 4's recipe otherwise), the demonstration
    on training seed ``50_005 + k`` for k = 0, 1, 2, ...; the first clone whose
    mean return on the validation seeds lies in ``WEAK_PRIOR_RANGE`` is kept.
    Returns the network and {"k", "validation_mean", "config", "tried", "demo_states"}."""
    from .evaluate import evaluate
    from .envs import VALIDATION_SEEDS
    from .imitation import ImitationConfig, train_student

    tried = []
    for k in range(candidates):
        config = ImitationConfig(demo_episodes=1, dagger_iterations=0, seed_offset=50_000 + k)
        student, history = train_student("BC", expert, config)
        score = evaluate(student, "weak prior", seeds=VALIDATION_SEEDS).mean
        tried.append(round(score, 1))
        if WEAK_PRIOR_RANGE[0] <= score <= WEAK_PRIOR_RANGE[1]:
            states = history["states"]
            return student, {"k": k, "validation_mean": score, "config": config, "tried": tried,
                             "demo_states": int(states[-1] if isinstance(states, (list, tuple)) else states)}
    raise RuntimeError(f"no one-demonstration clone among {candidates} scored in {WEAK_PRIOR_RANGE} "
                       f"on the validation seeds: {tried}")


def planner_result(prior: Agent, name: str, seeds: Sequence[int], config: MCTSConfig = MCTSConfig(),
                   perturbation: Perturbation | Mapping | None = None, value: Agent | None = None):
    """Plan one episode per seed and score them as an :class:`~lunarlab.evaluate.EvalResult`,
    through the artifact cache (the key: config, seeds, the networks' weights, this
    module's and the simulator's source). Also returns the planning record: the
    episodes, root visits per step, real steps, decisions, simulations, simulated steps, wall time."""
    import lunarlab.mcts as this_module
    import lunarlab.simulator as simulator_module
    from .artifacts import cached, fingerprint
    from .evaluate import from_episodes

    seeds = [int(s) for s in seeds]
    check_seeds_allowed(seeds)
    key = {"config": dataclasses.asdict(config), "seeds": seeds,
           "perturbation": dataclasses.asdict(Perturbation.from_any(perturbation)),
           "prior": fingerprint(prior) if isinstance(prior, nn.Module) else repr(prior),
           "value": fingerprint(value) if isinstance(value, nn.Module) else None}

    def build(_):
        start = time.perf_counter()
        out = plan_parallel(prior, seeds, config, perturbation, value=value)
        seconds = time.perf_counter() - start
        return {"episodes": [dict(seed=e.seed, observations=torch.from_numpy(e.observations),
                                  actions=torch.from_numpy(e.actions), rewards=torch.from_numpy(e.rewards),
                                  terminated=e.terminated, truncated=e.truncated) for e in out.episodes],
                "visits": [torch.from_numpy(v) for v in out.visits], "seconds": seconds,
                "simulations": out.simulations, "simulated_steps": out.simulated_steps,
                "decisions": out.decisions}

    art = cached("mcts-eval", key, build, code=[this_module, simulator_module])
    episodes = [Episode(seed=e["seed"], observations=e["observations"].numpy(), actions=e["actions"].numpy(),
                        rewards=e["rewards"].numpy(), terminated=e["terminated"], truncated=e["truncated"])
                for e in art["episodes"]]
    record = {"visits": [v.numpy() for v in art["visits"]], "seconds": art["seconds"],
              "steps": sum(len(e) for e in episodes), "decisions": art["decisions"], "simulations": art["simulations"],
              "simulated_steps": art["simulated_steps"], "episodes": episodes}
    return from_episodes(episodes, name, perturbation), record


def overrides(prior: Agent, episode: Episode, sure: float = 0.0) -> np.ndarray:
    """The steps of a planned ``episode`` where search took another action than ``prior``'s
    greedy one while the prior (its own softmax) gave that greedy action at least ``sure``."""
    p = softened_priors(scores_of(prior, episode.observations[:len(episode.actions)]), 1.0)
    return np.flatnonzero((p.argmax(axis=1) != episode.actions) & (p.max(axis=1) >= sure))


# ------------------------------------------------------------ MCTS self-play

@dataclasses.dataclass(frozen=True)
class SelfPlayConfig:
    generations: int = 4           # at most 6 (the bar)
    episodes: int = 8              # planned episodes per generation, on training seeds
    mcts: MCTSConfig = MCTSConfig(simulations=16, root_noise=0.25)
    target_temperature: float = 1.0  # training target = visits ** (1 / T), normalised
    trained_temperature: float | None = None  # priors' temperature once the net learned from search (None: mcts's)
    updates: int = 1500            # policy gradient steps per generation (warm start)
    value_updates: int = 1500      # value gradient steps per generation (warm start), on planned returns
    batch_size: int = 128
    lr: float = 1e-3
    dev_episodes: int = 30         # development seeds that pick the best generation
    seed_offset: int = 70_000      # first training seed of the planned episodes
    seed: int = 0                  # torch seed (minibatches)

    def __post_init__(self):
        if not 1 <= int(self.generations) <= 6:
            raise ValueError(f"generations must lie in 1..6, got {self.generations}")
        for name in ("episodes", "updates", "value_updates", "batch_size", "dev_episodes"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if not (self.target_temperature > 0 and self.lr > 0):
            raise ValueError("target_temperature and lr must be positive")
        if self.trained_temperature is not None and not self.trained_temperature > 0:
            raise ValueError(f"trained_temperature must be positive or None, got {self.trained_temperature}")
        check_training_seed(self.seed_offset)
        check_training_seed(self.seed_offset + self.generations * self.episodes - 1)


def visit_targets(visits: np.ndarray, temperature: float = 1.0) -> np.ndarray:
    """Root visit counts to a training distribution: ``N ** (1 / T)``, normalised per row."""
    v = np.asarray(visits, dtype=np.float64) ** (1.0 / temperature)
    if (v.sum(axis=1) == 0).any():
        raise ValueError("a step without visits (not searched: search_in_contact=False) has no visit target")
    return v / v.sum(axis=1, keepdims=True)


def distill(net: nn.Module, obs: np.ndarray, targets: np.ndarray, config: SelfPlayConfig,
            generator: torch.Generator) -> list[float]:
    """Cross-entropy of the network's softmax against the search's visit distribution."""
    x, y = torch.as_tensor(obs, dtype=torch.float32), torch.as_tensor(targets, dtype=torch.float32)
    optimizer = torch.optim.Adam(net.parameters(), lr=config.lr)
    losses = []
    net.train()
    for _ in range(config.updates):
        idx = torch.randint(len(x), (config.batch_size,), generator=generator)
        loss = -(y[idx] * torch.log_softmax(net(x[idx]), dim=1)).sum(dim=1).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    net.eval()
    return losses


def mcts_self_play(prior: PolicyNet, config: SelfPlayConfig = SelfPlayConfig(), progress: bool = True) -> dict:
    """MCTS self-play, no expert labels. The value starts as the prior's own
    (:func:`prior_value`). Each generation (1) plans episodes with the current network
    as prior and the current value at the leaves, (2) adds (state, visit distribution,
    discounted return-to-go) to the buffer, (3) trains the network on the whole buffer
    by cross-entropy and the value by squared error, (4) scores the network greedily on
    development seeds; the best generation (0 = the start) is kept, with its value."""
    from .envs import dev_seeds
    from .evaluate import evaluate

    began = cpu_seconds()      # with the planner's workers, once they finish
    torch.manual_seed(config.seed)
    generator = torch.Generator().manual_seed(config.seed)
    net = copy.deepcopy(prior).eval()
    value, value_info = (prior_value(prior, config.mcts.gamma) if config.mcts.leaf_value == "value"
                         else (None, {"states": 0}))
    dev = dev_seeds(config.dev_episodes)
    start = evaluate(net, "generation 0", seeds=dev)
    history = {"dev_mean": [start.mean], "planned_mean": [], "planned_landed": [], "loss": [],
               "states": [], "actions": [], "simulated_steps": 0}
    best = (start.mean, copy.deepcopy(net.state_dict()), value and copy.deepcopy(value.state_dict()))
    buffer_obs, buffer_targets, buffer_returns = [], [], []
    for g in progress_bar(range(config.generations), desc="self-play", disable=not progress):
        seeds = training_seeds(config.episodes, config.seed_offset + g * config.episodes)
        mcts = dataclasses.replace(config.mcts, seed=config.mcts.seed + g)
        if g > 0 and config.trained_temperature is not None:       # its priors now come from search
            mcts = dataclasses.replace(mcts, prior_temperature=config.trained_temperature)
        planned = plan_parallel(net, seeds, mcts, value=value)                  # 1. plan
        for e, v in zip(planned.episodes, planned.visits):                      # 2. store
            buffer_obs.append(e.observations[:-1])
            buffer_targets.append(visit_targets(v, config.target_temperature))
            buffer_returns.append(returns_to_go(e.rewards, mcts.gamma))
        history["simulated_steps"] += planned.simulated_steps
        history["planned_mean"].append(float(np.mean([e.ret for e in planned.episodes])))
        history["planned_landed"].append(sum(e.outcome == "landed" for e in planned.episodes))
        history["actions"].append(np.bincount(np.concatenate([e.actions for e in planned.episodes]),
                                              minlength=N_ACTIONS).tolist())
        obs = np.concatenate(buffer_obs)
        losses = distill(net, obs, np.concatenate(buffer_targets), config, generator)   # 3. train
        if value is not None:
            value = fit_value(obs, np.concatenate(buffer_returns), steps=config.value_updates,
                              seed=config.seed + g, start=value)
        history["loss"].append(losses)
        history["states"].append(int(len(obs)))
        score = evaluate(net, f"generation {g + 1}", seeds=dev).mean                # 4. evaluate
        history["dev_mean"].append(score)
        if score > best[0]:
            best = (score, copy.deepcopy(net.state_dict()), value and copy.deepcopy(value.state_dict()))
    history["best_generation"] = int(np.argmax(history["dev_mean"]))
    history["value_states"] = int(value_info["states"])      # the prior's own flights behind the first value
    history["cpu_seconds"] = cpu_seconds() - began
    return {"state_dict": best[1], "value_state_dict": best[2], "history": history}


def train_self_play(prior: PolicyNet, config: SelfPlayConfig = SelfPlayConfig(),
                    progress: bool = True) -> tuple[PolicyNet, PolicyNet | None, dict]:
    """:func:`mcts_self_play` through the artifact cache (key: config, prior's weights, code).
    Returns the best generation's network, its value network (None without a value leaf)
    and the history."""
    import lunarlab.mcts as this_module
    import lunarlab.simulator as simulator_module
    from .artifacts import cached, fingerprint

    key = {"config": dataclasses.asdict(config), "prior": fingerprint(prior)}
    art = cached("mcts-self-play", key, lambda _: mcts_self_play(prior, config, progress),
                 code=[this_module, simulator_module])
    net = PolicyNet(prior.hidden)
    net.load_state_dict(art["state_dict"])
    value = None
    if art["value_state_dict"] is not None:
        value = PolicyNet(n_actions=1)
        value.load_state_dict(art["value_state_dict"])
        value.eval()
    return net.eval(), value, art["history"]


# ------------------------------------------------------------ the course's planners (chapters 7 and 8)

# Chosen on development seeds in chapter 7: the leaf scored by the prior's learned value
# (discounted by 0.99) with no rollout, 16 simulations per step, and per prior the
# temperature of its softened priors: a weak one is softened; a strong one is sharpened,
# so that search overrides it only on clear evidence; it flies on its own while a leg
# touches, where the planner's model is least exact; and its search maximises the
# undiscounted return it is scored on (a discount pays for arriving sooner); and its search
# overrides it only when it values its own choice 2 points higher than the prior's (without
# that margin search overrode the prior in 22% of the steps and lost 33 of 700 flights where
# DAgger alone lost 2; with it, 1.7% and 5: --margins 0 2 5). A strong prior's failures are
# rare, so its settings were chosen on 700 development seeds (``benchmarks/mcts.py --strong 700``).
PLANNER = MCTSConfig(simulations=16, rollout_steps=0, leaf_value="value", gamma=0.99)
# The weak prior's planner holds each action for 4 steps: on development seeds it lifted the mean by +57.5
# over holding for 1 (benchmarks/mcts.py --repeats 1 2 4 8 --repeat-noise 0 1; 8 steps was worse than 4).
# Holding, it softens its priors further, T = 8 instead of the 4 chosen for a decision at every step:
# +32.6 and +33.2 per episode, 84 and 87 landings of 100 against 74 and 77, with the planner's noise
# drawn from two seeds (--weak-variants prior_temperature=2 prior_temperature=8 --repeat-noise 0 1).
PLANNERS = {"weak prior": dataclasses.replace(PLANNER, prior_temperature=8.0, repeat=4),
            "DAgger": dataclasses.replace(PLANNER, prior_temperature=0.5, search_in_contact=False, gamma=1.0,
                                          override_margin=2.0)}
# Self-play's planner is the weak prior's own at the bar's 32 simulations, with root noise. Taught by it, the
# network lifted its start by +137.9 on development seeds 100-199, on average over five training seeds and better
# on all five, against +79.2 for the planner that decided at every step (T = 4, 16 simulations; 32 simulations at
# every step did worse): benchmarks/mcts.py --self-play 0 1 2 3 4 --recipe, chapter 7. Its targets are the visit
# counts sharpened (N ** 5): fitted to the raw counts, the greedy network got worse than its start on development
# seeds. The other settings tried, one at a time over 3 training seeds (--recipe FIELD=VALUE), did no better.
SELF_PLAY = SelfPlayConfig(generations=6, trained_temperature=1.0,   # a net trained on search is trusted as it is
                           target_temperature=0.2,
                           mcts=dataclasses.replace(PLANNERS["weak prior"], simulations=32, root_noise=0.25))


def planner_fingerprint(prior: nn.Module, value: nn.Module | None, config: MCTSConfig) -> str:
    """Changes whenever the planner would fly differently: its networks, config or code."""
    import lunarlab.mcts as this_module
    import lunarlab.simulator as simulator_module
    from .artifacts import cache_key, fingerprint

    return cache_key("planner", {"prior": fingerprint(prior), "value": value and fingerprint(value),
                                 "config": dataclasses.asdict(config)}, code=[this_module, simulator_module])


def course_agent(name: str, load: Callable, progress: bool = True) -> dict:
    """The registry's hook (``lunarlab.agents``): chapter 7's planner with the DAgger prior
    (``mcts-dagger``, flown by search: 100 seeds in the nominal world, the first 10 in a
    perturbed one) and the network MCTS self-play trained from the weak prior (``mcts-net``,
    flown greedily without search). ``load`` is the registry's loader."""
    from .artifacts import fingerprint

    if name not in ("mcts-dagger", "mcts-net"):
        raise ValueError(f"lunarlab.mcts provides the agents 'mcts-dagger' and 'mcts-net', not {name!r}")
    if name == "mcts-dagger":
        prior = load("dagger", progress).policy
        config = PLANNERS["DAgger"]
        value, info = prior_value(prior, config.gamma)

        def fly(seeds, perturbation=None):
            return planner_result(prior, "MCTS (DAgger prior)", seeds, config, perturbation, value=value)
        return {"policy": None, "fingerprint": planner_fingerprint(prior, value, config),
                "evaluate": lambda seeds, perturbation: fly(seeds, perturbation)[0],
                "episodes": lambda seeds: fly(seeds)[1]["episodes"],
                "max_seeds": {"nominal": 100, "perturbed": 10},
                "cost": {"env_steps": info["states"], "expert_labels": 0, "simulated_steps": 0,
                         "minutes": info["cpu_seconds"] / 60, "upstream": ["dagger"]}}
    weak, weak_info = weak_prior(load("expert", progress).policy)
    net, _, history = train_self_play(weak, SELF_PLAY, progress=progress)
    return {"policy": net, "fingerprint": fingerprint(net), "history": history,
            "cost": {"env_steps": history["states"][-1] + history["value_states"],
                     "expert_labels": weak_info["demo_states"], "simulated_steps": history["simulated_steps"],
                     "minutes": history["cpu_seconds"] / 60, "upstream": ["expert"]}}
