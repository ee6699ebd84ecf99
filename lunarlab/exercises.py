"""The checks behind the exercise cells.

Each exercise gives the student a stub whose body raises NotImplementedError.
A check calls the student's function on a few inputs and compares it with the
reference. Three verdicts:

* not attempted (the stub still raises NotImplementedError): reported, and the
  notebook goes on, so a student edition runs to the end;
* wrong: :class:`ExerciseFailed` (an AssertionError) naming the input, the
  expected and the actual value;
* right: a one-line confirmation.
"""

from __future__ import annotations

from typing import Any, Callable, Iterable, Sequence

import numpy as np


class ExerciseFailed(AssertionError):
    """A student's answer disagreed with the reference."""


class Verdict:
    """What a check concluded: ``passed`` is True (right) or False (not attempted).

    It shows as its message, so a check cell's output is one readable line.
    """

    def __init__(self, passed: bool, message: str):
        self.passed, self.message = passed, message

    def __bool__(self) -> bool:
        return self.passed

    def __repr__(self) -> str:
        return self.message


def _close(expected: Any, actual: Any, atol: float) -> bool:
    try:
        e, a = np.asarray(expected, dtype=float), np.asarray(actual, dtype=float)
    except (TypeError, ValueError):
        return False
    return e.shape == a.shape and bool(np.allclose(e, a, atol=atol, rtol=1e-6))


def run_check(name: str, student: Callable, cases: Iterable[tuple[tuple, Any]],
              atol: float = 1e-6, compare: Callable[[Any, Any], bool] | None = None) -> Verdict:
    """Call ``student(*args)`` for each ``(args, expected)`` case.

    Returns a true :class:`Verdict` when every case matches and a false one when
    the exercise is not attempted yet; raises :class:`ExerciseFailed` on the
    first wrong case.
    """
    compare = compare or (lambda e, a: _close(e, a, atol))
    for args, expected in cases:
        try:
            actual = student(*args)
        except NotImplementedError:
            return Verdict(False, f"[{name}] not attempted yet: fill in the function above "
                                  "and run this cell again.")
        if not compare(expected, actual):
            shown = ", ".join(_short(a) for a in args)
            raise ExerciseFailed(
                f"[{name}] wrong answer\n  input:    ({shown})\n  expected: {_short(expected)}\n"
                f"  actual:   {_short(actual)}"
            )
    return Verdict(True, f"[{name}] correct: all checks passed.")


def _short(value: Any, limit: int = 200) -> str:
    if isinstance(value, np.ndarray):
        text = np.array2string(value, precision=4, threshold=12)
    elif callable(value):
        text = getattr(value, "__name__", "a function")
    else:
        text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


# ------------------------------------------------------------ chapter 1

def reference_discounted_return(rewards: Sequence[float], gamma: float) -> float:
    return float(sum(gamma ** t * r for t, r in enumerate(rewards)))


def check_discounted_return(student: Callable[[Sequence[float], float], float]) -> Verdict:
    """Exercise 1: G = sum_t gamma^t r_t, with t counted from 0."""
    cases = [
        (([1.0, 1.0, 1.0], 0.5), 1.75),
        (([5.0], 0.9), 5.0),
        (([], 0.99), 0.0),
        (([0.0, 0.0, 10.0], 0.9), 8.1),
        (([1.0, -2.0, 3.0, -4.0], 1.0), -2.0),
        (([3.0, 2.0, 1.0], 0.0), 3.0),
    ]
    return run_check("discounted return", student, [((list(r), g), e) for (r, g), e in cases])


# ------------------------------------------------------------ chapter 3

def reference_huber(prediction, target, delta=1.0):
    """Mean Huber loss: 0.5 x^2 where |x| <= delta, delta (|x| - 0.5 delta) beyond."""
    import torch

    x = (prediction - target).abs()
    return torch.where(x <= delta, 0.5 * x ** 2, delta * (x - 0.5 * delta)).mean()


def check_huber(student: Callable) -> Verdict:
    """Exercise 3a: the Huber loss, for any threshold delta."""
    import torch

    g = torch.Generator().manual_seed(2)
    cases = []
    for n, scale, delta in ((1, 0.3, 1.0), (8, 5.0, 1.0), (50, 3.0, 2.0), (20, 10.0, 0.5)):
        pred, target = torch.randn(n, generator=g) * scale, torch.randn(n, generator=g) * scale
        cases.append(((pred, target, delta), float(reference_huber(pred, target, delta))))
    as_float = lambda e, a: _close(e, float(a) if hasattr(a, "__float__") else a, 1e-5)
    return run_check("Huber loss", student, cases, compare=as_float)


def reference_n_step_returns(rewards, n, gamma, terminated):
    """For each step t of one episode: the n-step return, the discount gamma ** m that
    multiplies its bootstrap value (m = steps summed, fewer near the end) and whether
    the bootstrap is dropped (1.0 only for the steps whose window reaches a real
    termination; a time-limit cut is bootstrapped). Computed with the library's
    NStepWriter, the code the expert was trained with."""
    from .dqn import NStepWriter, ReplayBuffer

    T = len(rewards)
    buffer = ReplayBuffer(max(T, 1), np.random.default_rng(0))
    writer = NStepWriter(buffer, n, gamma)
    obs = np.zeros(8, np.float32)
    for t, r in enumerate(rewards):
        last = t == T - 1
        writer.step(obs, 0, r, obs, terminated=last and terminated, truncated=last and not terminated)
    return buffer.ret[:T].astype(float), buffer.discount[:T].astype(float), buffer.done[:T].astype(float)


def check_n_step_returns(student: Callable) -> Verdict:
    """Exercise 3b: n-step returns of one episode, ending in a termination or a cut."""
    raw = [([1.0, 2.0, 3.0, 4.0, 5.0], 2, 0.5, True), ([1.0, 2.0, 3.0, 4.0, 5.0], 2, 0.5, False),
           ([0.0, 0.0, 100.0], 5, 0.9, True), ([-1.0, 0.5, 2.0, -3.0], 1, 0.99, False),
           ([2.0, -1.0, 0.0, 4.0, 1.0, 3.0, -2.0], 3, 0.8, True)]

    def same(e, a):
        try:
            return len(a) == 3 and all(_close(x, y, 1e-5) for x, y in zip(e, a))
        except TypeError:
            return False

    return run_check("n-step returns", student,
                     [((r, n, g, d), reference_n_step_returns(r, n, g, d)) for r, n, g, d in raw],
                     compare=same)


# ------------------------------------------------------------ chapter 2

def reference_noise_matched(config):
    """The road's config with demonstrations as noisy as deployment."""
    import dataclasses

    return dataclasses.replace(config, demo_noise=config.test_noise, demo_spread=config.test_spread)


def check_noise_matched(student: Callable) -> Verdict:
    """Exercise 2b: a RoadConfig whose demonstrations use the deployment noise and spread,
    every other field unchanged (the deployment settings themselves included)."""
    import dataclasses

    from .road import RoadConfig

    configs = [RoadConfig(), RoadConfig(test_noise=0.03, test_spread=0.07, horizon=120),
               RoadConfig(demo_noise=0.01, demo_spread=0.0, test_noise=0.05, test_spread=0.02,
                          demo_episodes=5)]

    def same(expected, actual):
        return isinstance(actual, RoadConfig) and dataclasses.asdict(expected) == dataclasses.asdict(actual)

    return run_check("noise-matched demonstrations", student,
                     [((c,), reference_noise_matched(c)) for c in configs], compare=same)


def reference_aggregate_disagreements(S_agg, a_agg, S_new, a_learner, expert_label, tol):
    """DAgger's aggregation, asking the expert only about the new states where the
    learner's move differs from the expert's by more than ``tol``."""
    labels = expert_label(S_new)
    wrong = np.abs(np.asarray(a_learner) - labels) > tol
    return np.vstack([S_agg, S_new[wrong]]), np.concatenate([a_agg, labels[wrong]])


def check_aggregate_disagreements(student: Callable) -> Verdict:
    """Exercise 2a: aggregation restricted to the states the learner gets wrong."""
    S_agg = np.array([[0.0, 0.1], [0.1, 0.2]])
    a_agg = np.array([0.05, -0.02])
    S_new = np.array([[0.2, 0.9], [0.3, -0.4], [0.4, 0.0], [0.5, 0.1]])
    a_learner = np.array([0.15, 0.15, 0.001, -0.06])

    def label(S):
        return np.clip(-0.5 * np.asarray(S)[:, 1], -0.15, 0.15)

    def same(expected, actual):
        try:
            (S_e, a_e), (S_a, a_a) = expected, actual
        except (TypeError, ValueError):
            return False
        return _close(S_e, S_a, 1e-9) and _close(a_e, a_a, 1e-9)

    cases = []
    for old, tol in (((S_agg, a_agg), 0.02), ((S_agg, a_agg), 0.0005),
                     ((S_agg[:0], a_agg[:0]), 0.005)):
        args = (*old, S_new, a_learner, label, tol)
        cases.append((args, reference_aggregate_disagreements(*args)))
    return run_check("aggregation of disagreements", student, cases, compare=same)


# ------------------------------------------------------------ chapter 4: behavioral cloning

def check_cloning_loss(student: Callable) -> Verdict:
    """Exercise: the cloning loss, mean cross-entropy of logits against expert actions."""
    import torch
    import torch.nn.functional as F

    g = torch.Generator().manual_seed(0)
    cases = []
    for n in (1, 5, 64):
        logits = torch.randn(n, 4, generator=g) * 3
        actions = torch.randint(0, 4, (n,), generator=g)
        cases.append(((logits, actions), float(F.cross_entropy(logits, actions))))
    as_float = lambda e, a: _close(e, float(a) if hasattr(a, "__float__") else a, 1e-5)
    return run_check("cloning loss", student, cases, compare=as_float)


def reference_weighted_cloning_loss(logits, expert_actions, weights):
    """sum_i w_i * (-log softmax(logits_i)[a_i]) / sum_i w_i."""
    import torch

    nll = -torch.log_softmax(logits, dim=1)[torch.arange(len(expert_actions)), expert_actions]
    return (weights * nll).sum() / weights.sum()


def check_weighted_cloning_loss(student: Callable) -> Verdict:
    """Exercise 4b: the cloning loss with one weight per state, normalised by the weights."""
    import torch

    g = torch.Generator().manual_seed(1)
    cases = []
    for n in (1, 6, 50):
        logits = torch.randn(n, 4, generator=g) * 3
        actions = torch.randint(0, 4, (n,), generator=g)
        weights = torch.rand(n, generator=g) * 2 + 0.05
        cases.append(((logits, actions, weights),
                      float(reference_weighted_cloning_loss(logits, actions, weights))))
    # equal weights give the plain loss, whatever their size
    logits, actions = cases[-1][0][:2]
    for w in (1.0, 7.0):
        weights = torch.full((len(actions),), w)
        cases.append(((logits, actions, weights),
                      float(reference_weighted_cloning_loss(logits, actions, weights))))
    as_float = lambda e, a: _close(e, float(a) if hasattr(a, "__float__") else a, 1e-5)
    return run_check("weighted cloning loss", student, cases, compare=as_float)


# ------------------------------------------------------------ chapter 5: DAgger

def reference_masked_disagreement(expert_actions, student_actions, min_running):
    """Per step: the share of running episodes whose two actions differ, NaN where fewer
    than ``min_running`` episodes are still running."""
    horizon = max(len(a) for a in student_actions)
    differ, running = np.zeros(horizon), np.zeros(horizon)
    for e, s in zip(expert_actions, student_actions):
        differ[:len(s)] += np.asarray(e) != np.asarray(s)
        running[:len(s)] += 1
    return np.where(running >= min_running, differ / np.maximum(running, 1), np.nan)


def check_masked_disagreement(student: Callable) -> Verdict:
    """Exercise 5a: disagreement per step among running episodes, masked where few run."""
    expert = [np.array([0, 1, 2, 2]), np.array([3, 3]), np.array([2, 2, 2, 0, 1, 1]),
              np.array([1, 1, 1])]
    learner = [np.array([0, 2, 2, 1]), np.array([3, 0]), np.array([1, 2, 2, 0, 1, 3]),
               np.array([1, 0, 1])]
    cases = [((expert, learner, k), reference_masked_disagreement(expert, learner, k))
             for k in (1, 2, 3, 4)]
    cases.append(((expert[:1], learner[:1], 1), reference_masked_disagreement(expert[:1], learner[:1], 1)))

    def same(e, a):
        try:
            e, a = np.asarray(e, dtype=float), np.asarray(a, dtype=float)
        except (TypeError, ValueError):
            return False
        return e.shape == a.shape and bool(np.allclose(e, a, atol=1e-9, equal_nan=True))

    return run_check("masked disagreement", student, cases, compare=same)


def reference_dagger_round(student, expert, data, seeds, share, rng):
    """One DAgger round: fly the student (random actions on ``share`` of the steps), label
    every visited state with the expert, return the old data plus the new."""
    from .imitation import label, visited_states, with_random_actions
    from .rollout import run_episodes

    episodes = run_episodes(with_random_actions(student, share, rng), seeds)
    return data + label(expert, visited_states(episodes), [e.ret for e in episodes])


def check_dagger_round(student_fn: Callable) -> Verdict:
    """Exercise 5b: one round of DAgger's collect, label, aggregate, on LunarLander, with
    a crude rule as the student and Gymnasium's controller as the expert."""
    from .envs import training_seeds
    from .imitation import label
    from .rollout import heuristic_policy

    def student(obs):   # fires the main engine when falling fast, else a side engine by tilt
        obs = np.asarray(obs)
        action = np.where(obs[:, 3] < -0.3, 2, np.where(obs[:, 4] > 0, 3, 1))
        return np.eye(4, dtype=np.float32)[action]

    expert = heuristic_policy
    start = label(expert, np.zeros((3, 8), np.float32), [0.0])
    seeds = training_seeds(2, 99_000)

    def same(expected, actual):
        try:
            return (len(actual) == len(expected)
                    and _close(expected.observations, actual.observations, 1e-6)
                    and np.array_equal(expected.actions, actual.actions))
        except (TypeError, AttributeError):
            return False

    cases = []
    for share in (0.0, 0.5):
        args = lambda: (student, expert, start, seeds, share, np.random.default_rng(3))
        cases.append((args(), reference_dagger_round(*args())))
    return run_check("DAgger round", student_fn, cases, compare=same)


# ------------------------------------------------------------ chapter 6: self-play

def check_pfsp_weights(student: Callable) -> Verdict:
    """Exercise: opponent probabilities from win rates, most mass near a 50% win rate."""
    from .selfplay import pfsp_weights

    cases = [((np.array(p),), pfsp_weights(np.array(p))) for p in
             ([0.5], [0.1, 0.5, 0.9], [0.0, 1.0, 0.3, 0.6], [0.2, 0.2, 0.8])]
    return run_check("PFSP opponent weights", student, cases, atol=1e-6)


def check_kl_to_previous(student: Callable) -> Verdict:
    """Exercise: mean KL(previous || current) between two softmax policies, from logits."""
    import torch

    from .selfplay import kl_to_previous

    g = torch.Generator().manual_seed(0)
    cases = []
    for n in (1, 6, 32):
        prev, cur = torch.randn(n, 4, generator=g) * 2, torch.randn(n, 4, generator=g) * 2
        cases.append(((prev, cur), float(kl_to_previous(prev, cur))))
    as_float = lambda e, a: _close(e, float(a) if hasattr(a, "__float__") else a, 1e-5)
    return run_check("KL to the previous generation", student, cases, compare=as_float)


# ------------------------------------------------------------ chapter 7: MCTS

def check_puct_score(student: Callable) -> Verdict:
    """Exercise: PUCT for one node, ``q_norm + c * prior * sqrt(N) / (1 + n)`` per action,
    where N is the node's visits (at least 1) and n each action's."""
    from .mcts import MinMax, Node, puct_scores

    cases = []
    for q, prior, n, c in (([0.2, 0.9, 0.5, 0.0], [0.4, 0.1, 0.3, 0.2], [3, 1, 2, 1], 1.0),
                           ([0.0, 0.0, 0.0, 0.0], [0.7, 0.1, 0.1, 0.1], [0, 0, 0, 0], 1.5),
                           ([1.0, 0.5, 0.25, 0.0], [0.25] * 4, [10, 4, 1, 1], 0.5)):
        node = Node(np.array(prior, dtype=float))
        node.N = np.array(n, dtype=float)
        node.W = np.array(q, dtype=float) * node.N
        bounds = MinMax()
        bounds.update(0.0)
        bounds.update(1.0)                      # Q already lies in [0, 1]
        q_in = np.where(node.N > 0, node.W / np.maximum(node.N, 1),
                        node.W.sum() / node.N.sum() if node.N.sum() else 0.0)
        cases.append(((q_in, node.prior.copy(), node.N.copy(), c), puct_scores(node, bounds, c)))
    return run_check("PUCT score", student, cases, atol=1e-6)


def check_visit_target(student: Callable) -> Verdict:
    """Exercise: root visit counts to a training distribution, ``N ** (1 / T)`` normalised."""
    from .mcts import visit_targets

    cases = []
    for visits, t in (([[6, 2, 0, 2]], 1.0), ([[6, 2, 0, 2]], 0.5), ([[1, 1, 1, 13], [4, 4, 8, 0]], 2.0),
                      ([[3, 0, 0, 0]], 0.25)):
        v = np.array(visits, dtype=float)
        cases.append(((v.copy(), t), visit_targets(v, t)))
    return run_check("visit counts to a target", student, cases, atol=1e-6)


def _backed_up(fn: Callable, actions: Sequence[int], rewards: Sequence[float], leaf_return: float,
               gamma: float) -> np.ndarray:
    """Build a path of nodes that already hold some visits, call ``fn(path, rewards,
    leaf_return, gamma)`` and return every node's (N, W) after it, one row per node."""
    from .mcts import Node

    path = []
    for depth, a in enumerate(actions):
        node = Node(np.full(4, 0.25))
        node.N = np.array([2.0, 1.0, 3.0, 1.0]) + depth
        node.W = np.array([1.0, -2.0, 4.5, 0.5]) * (depth + 1)
        path.append((node, int(a)))
    fn(path, list(rewards), float(leaf_return), float(gamma))
    return np.stack([np.concatenate([node.N, node.W]) for node, _ in path])


def check_backup(student: Callable) -> Verdict:
    """Exercise: back up one simulation along its path of (node, action) edges, in place:
    from the leaf up ``G <- r + gamma * G`` (G starts at the leaf's return), then at
    that edge ``N += 1`` and ``W += G``."""
    from .mcts import MinMax, backup

    def reference(path, rewards, leaf_return, gamma):
        backup(path, rewards, leaf_return, MinMax(), gamma)

    cases = []
    for actions, rewards, leaf, gamma in (([2, 0, 3], [1.0, -2.0, 0.5], 10.0, 0.9),
                                          ([1], [3.0], -4.0, 0.5),
                                          ([0, 2, 2, 1], [0.0, 1.0, 0.0, -1.0], 6.0, 0.8),
                                          ([3, 3], [-1.0, 2.0], 0.0, 1.0)):
        cases.append(((actions, rewards, leaf, gamma), _backed_up(reference, actions, rewards, leaf, gamma)))
    return run_check("backup along a path", lambda a, r, g, gamma: _backed_up(student, a, r, g, gamma),
                     cases, atol=1e-6)
