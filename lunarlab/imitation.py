"""Learning from an expert: demonstrations, behavioral cloning, DAgger.

Read top to bottom:

1. :class:`Demonstrations` holds labelled states: observations, the expert's
   action for each, the expert's action scores, and the returns of the
   episodes they came from.
2. :func:`demonstrations` records the expert's own episodes on training seeds.
3. :func:`fit` trains a student network by cross-entropy on the expert's
   actions, one history entry per epoch.
4. :func:`behavioral_cloning` is ``fit`` on the expert's demonstrations.
5. :func:`dagger` starts from behavioral cloning, then repeats: roll out the
   student (a share of its actions replaced by random ones), label the states
   *it* visited with the expert, aggregate, refit.

The expert is any agent (a torch module or a function from observations to
action scores); the student is a :class:`lunarlab.nets.PolicyNet` whose
outputs are logits. Seeds come from :class:`ImitationConfig` and are training
seeds only: demonstrations from ``seed_offset`` up, DAgger's rollouts after them.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from .envs import MAX_STEPS, N_ACTIONS, VALIDATION_SEEDS, check_training_seed, training_seeds
from .evaluate import evaluate
from .nets import PolicyNet
from .rollout import Agent, greedy_actions, run_episodes, scores_of
from .workers import cpu_seconds, parallel_map


@dataclasses.dataclass(frozen=True)
class ImitationConfig:
    demo_episodes: int = 20        # expert episodes for behavioral cloning
    updates: int = 4000            # gradient steps per fit (whole epochs, rounded up)
    batch_size: int = 128
    lr: float = 1e-3               # at the start of each fit; it decays to 0 along a cosine
    weight_decay: float = 0.0
    hidden: tuple[int, ...] = (128, 128)
    dagger_iterations: int = 5     # rounds of roll out, label, aggregate, refit
    dagger_episodes: int = 5       # student episodes labelled per round
    rollout_noise: float = 0.2     # share of DAgger's rollout steps flown with a random action
    holdout_episodes: int = 5      # expert episodes kept aside to measure action matching
    seed: int = 0                  # torch seed for initialisation and minibatches
    seed_offset: int = 50_000      # first training seed used for episodes

    def __post_init__(self):
        positive = ("demo_episodes", "updates", "batch_size", "dagger_episodes", "holdout_episodes")
        for name in positive:
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.dagger_iterations < 0:
            raise ValueError(f"dagger_iterations must be >= 0, got {self.dagger_iterations}")
        if not 0.0 <= self.rollout_noise < 1.0:
            raise ValueError(f"rollout_noise must lie in [0, 1), got {self.rollout_noise}")
        if not self.lr > 0:
            raise ValueError(f"lr must be positive, got {self.lr}")
        check_training_seed(self.seed_offset)
        check_training_seed(self.seed_offset + self.seeds_needed - 1)

    @property
    def seeds_needed(self) -> int:
        return self.holdout_episodes + self.demo_episodes + self.dagger_iterations * self.dagger_episodes

    def seeds(self, part: str) -> list[int]:
        """Disjoint training seeds for 'holdout', 'demo' and 'dagger' episodes."""
        sizes = {"holdout": self.holdout_episodes, "demo": self.demo_episodes,
                 "dagger": self.dagger_iterations * self.dagger_episodes}
        start = self.seed_offset
        for name, n in sizes.items():
            if name == part:
                return training_seeds(n, start)
            start += n
        raise ValueError(f"unknown seed part {part!r}: one of {list(sizes)}")


@dataclasses.dataclass
class Demonstrations:
    observations: np.ndarray   # (n, 8) float32
    actions: np.ndarray        # (n,) the expert's greedy action in each state
    scores: np.ndarray         # (n, 4) the expert's action scores
    returns: np.ndarray        # return of each episode the states came from

    def __len__(self) -> int:
        return len(self.actions)

    def __add__(self, other: "Demonstrations") -> "Demonstrations":
        return Demonstrations(*(np.concatenate([a, b]) for a, b in zip(self.astuple(), other.astuple())))

    def astuple(self):
        return self.observations, self.actions, self.scores, self.returns


def label(expert: Agent, observations: np.ndarray, returns: Sequence[float] = ()) -> Demonstrations:
    """The expert's labels (greedy action and scores) for the given states."""
    obs = np.asarray(observations, dtype=np.float32)
    scores = scores_of(expert, obs).astype(np.float32)
    return Demonstrations(obs, scores.argmax(axis=1), scores, np.asarray(returns, dtype=np.float64))


def visited_states(episodes) -> np.ndarray:
    """Every state in which an action was taken (the final observation is dropped)."""
    return np.concatenate([e.observations[:-1] for e in episodes])


def with_random_actions(agent: Agent, share: float, rng: np.random.Generator) -> Agent:
    """``agent``, except that on about ``share`` of the steps it takes a uniformly
    random action instead of its own."""
    if share == 0:
        return agent

    def act(obs):
        scores = scores_of(agent, obs).copy()
        swap = rng.random(len(scores)) < share
        scores[swap] = np.eye(N_ACTIONS, dtype=scores.dtype)[rng.integers(0, N_ACTIONS, swap.sum())]
        return scores
    return act


def demonstrations(expert: Agent, seeds: Sequence[int]) -> Demonstrations:
    """The expert's own episodes on ``seeds`` (training seeds), labelled by the expert."""
    episodes = run_episodes(expert, [check_training_seed(s) for s in seeds])
    return label(expert, visited_states(episodes), [e.ret for e in episodes])


def accuracy(student: Agent, data: Demonstrations) -> float:
    """Share of states where the student's greedy action is the expert's."""
    return float((greedy_actions(student, data.observations) == data.actions).mean())


def score_gap(scores: np.ndarray) -> np.ndarray:
    """Per state, the expert's best action score minus its second best: the least
    a wrong choice costs, in the expert's own units (0 where two actions tie)."""
    top2 = np.sort(np.asarray(scores, dtype=np.float64), axis=1)[:, -2:]
    return top2[:, 1] - top2[:, 0]


def accuracy_by_gap(student: Agent, data: Demonstrations, bins: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Action matching within quantile bins of the expert's :func:`score_gap`:
    returns the ``bins + 1`` bin edges and the student's accuracy in each bin."""
    gap = score_gap(data.scores)
    edges = np.quantile(gap, np.linspace(0, 1, bins + 1))
    which = np.clip(np.searchsorted(edges, gap, side="right") - 1, 0, bins - 1)
    match = greedy_actions(student, data.observations) == data.actions
    return edges, np.array([match[which == b].mean() for b in range(bins)])


def fit(student: PolicyNet, data: Demonstrations, config: ImitationConfig,
        generator: torch.Generator, updates: int) -> list[float]:
    """Cross-entropy training of ``student`` on the expert's actions, for about
    ``updates`` gradient steps in whole epochs; returns the mean loss of each epoch.

    The learning rate falls from ``config.lr`` to zero along a cosine, so the
    student ends at a settled fit rather than wherever the last noisy minibatch
    left it."""
    obs = torch.from_numpy(data.observations)
    actions = torch.from_numpy(data.actions).long()
    opt = torch.optim.Adam(student.parameters(), lr=config.lr, weight_decay=config.weight_decay, fused=True)
    batches_per_epoch = -(-len(obs) // config.batch_size)
    epochs = -(-updates // batches_per_epoch)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs * batches_per_epoch)
    losses = []
    student.train()
    for _ in range(epochs):
        order = torch.randperm(len(obs), generator=generator)
        total = 0.0
        for start in range(0, len(obs), config.batch_size):
            idx = order[start:start + config.batch_size]
            loss = F.cross_entropy(student(obs[idx]), actions[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            schedule.step()
            total += loss.item() * len(idx)
        losses.append(total / len(obs))
    student.eval()
    return losses


def new_student(config: ImitationConfig) -> tuple[PolicyNet, torch.Generator]:
    """A freshly initialised student and the generator that orders its minibatches,
    both seeded from ``config.seed``."""
    torch.manual_seed(config.seed)
    generator = torch.Generator().manual_seed(config.seed)
    return PolicyNet(config.hidden), generator


def behavioral_cloning(expert: Agent, config: ImitationConfig = ImitationConfig()) -> dict:
    """Clone ``expert`` from ``config.demo_episodes`` demonstrations.

    Returns an artifact: the student's state dict and a history with the loss
    per epoch, the action-matching accuracy on held-out expert states, the
    dataset size and the training's CPU seconds.
    """
    start = cpu_seconds()
    holdout = demonstrations(expert, config.seeds("holdout"))
    data = demonstrations(expert, config.seeds("demo"))
    student, generator = new_student(config)
    losses = fit(student, data, config, generator, config.updates)
    return {"state_dict": student.state_dict(),
            "history": {"loss": losses, "accuracy": accuracy(student, holdout),
                        "states": len(data), "labelled_episodes": config.demo_episodes,
                        "demo_return_mean": float(data.returns.mean()),
                        "cpu_seconds": cpu_seconds() - start}}


def dagger(expert: Agent, config: ImitationConfig = ImitationConfig()) -> dict:
    """DAgger: behavioral cloning, then ``dagger_iterations`` rounds of
    roll out the student, label its states with the expert, aggregate, refit.

    In the rollouts a share ``config.rollout_noise`` of the student's actions is
    replaced by random ones, so that the expert also labels the states just off
    the student's path, where its rarer mistakes would take it (the idea of DART,
    Laskey et al. 2017, applied to the student's flights). Each refit trains a
    fresh student on all the data aggregated so far; the result is the last one.
    History: per round (round 0 is the BC start) the loss per epoch, the
    action-matching accuracy on held-out expert states, the validation score
    (mean minus standard deviation on the validation seeds, never the
    evaluation seeds), the data set size, and the median :func:`score_gap` of
    the states labelled that round (round 0: the demonstrations); per rollout
    round the share of visited states where the student's own choice differs
    from the expert's, and the mean return of those (noisy) rollouts; and the
    training's CPU seconds.
    """
    start = cpu_seconds()
    holdout = demonstrations(expert, config.seeds("holdout"))
    data = demonstrations(expert, config.seeds("demo"))
    rollout_seeds = config.seeds("dagger")
    student, generator = new_student(config)
    noise = np.random.default_rng(config.seed)
    history = {"loss": [], "accuracy": [], "validation": [], "disagreement": [], "rollout_return": [],
               "states": [], "median_gap": [float(np.median(score_gap(data.scores)))]}

    def record(losses):
        history["loss"].append(losses)
        history["accuracy"].append(accuracy(student, holdout))
        history["states"].append(len(data))
        result = evaluate(student, "validation", seeds=VALIDATION_SEEDS)
        history["validation"].append(result.mean - result.std)

    record(fit(student, data, config, generator, config.updates))
    for i in range(config.dagger_iterations):
        seeds = rollout_seeds[i * config.dagger_episodes:(i + 1) * config.dagger_episodes]
        episodes = run_episodes(with_random_actions(student, config.rollout_noise, noise), seeds)
        states = visited_states(episodes)                        # the student's own states
        new = label(expert, states, [e.ret for e in episodes])   # expert labels
        history["disagreement"].append(float((greedy_actions(student, states) != new.actions).mean()))
        history["rollout_return"].append(float(new.returns.mean()))
        history["median_gap"].append(float(np.median(score_gap(new.scores))))
        data = data + new                                        # aggregate
        student, generator = new_student(config)                # refit
        record(fit(student, data, config, generator, config.updates))
    history["labelled_episodes"] = config.demo_episodes + config.dagger_iterations * config.dagger_episodes
    history["cpu_seconds"] = cpu_seconds() - start
    return {"state_dict": student.state_dict(), "history": history}


def load_student(artifact: dict, config: ImitationConfig) -> PolicyNet:
    net = PolicyNet(config.hidden)
    net.load_state_dict(artifact["state_dict"])
    return net.eval()


METHODS = {"BC": behavioral_cloning, "DAgger": dagger}


def train_student(method: str, expert: torch.nn.Module,
                  config: ImitationConfig = ImitationConfig()) -> tuple[PolicyNet, dict]:
    """``method`` ('BC' or 'DAgger') from ``expert``, through the artifact cache.

    The cache key holds the config, this module's source and a fingerprint of
    the expert's weights, so a retrained expert retrains its students.
    """
    import lunarlab.imitation as this_module
    from .artifacts import cached, fingerprint

    if method not in METHODS:
        raise ValueError(f"unknown imitation method {method!r}: one of {list(METHODS)}")
    key = {"config": dataclasses.asdict(config), "expert": fingerprint(expert)}
    artifact = cached(f"student-{method.lower()}", key, lambda _: METHODS[method](expert, config),
                      code=[this_module])
    return load_student(artifact, config), artifact["history"]


# ------------------------------------------------------------ measurements

def disagreement_over_time(expert_actions: Sequence[np.ndarray], student_actions: Sequence[np.ndarray]) -> np.ndarray:
    """Per step t, the share of episodes still running at t in which the student's
    action differs from the expert's. One entry per step of the longest episode."""
    horizon = max(len(a) for a in student_actions)
    differ, running = np.zeros(horizon), np.zeros(horizon)
    for e, s in zip(expert_actions, student_actions):
        differ[:len(s)] += np.asarray(e) != np.asarray(s)
        running[:len(s)] += 1
    return differ / running


def time_profile(student: Agent, expert: Agent, seeds: Sequence[int]) -> dict:
    """Compounding error on LunarLander: run ``student`` and measure, step by step, how
    often its action differs from the expert's (among episodes still running), and the
    shares of episodes that have landed and that have crashed by then."""
    episodes = run_episodes(student, seeds)
    rate = disagreement_over_time([greedy_actions(expert, e.observations[:-1]) for e in episodes],
                                  [e.actions for e in episodes])
    steps = np.arange(MAX_STEPS)

    def share_by_step(outcome):
        ends = np.array([len(e) - 1 for e in episodes if e.outcome == outcome])
        return np.array([(ends <= t).sum() for t in steps]) / len(episodes)

    return {"disagreement": rate, "landed": share_by_step("landed"), "crashed": share_by_step("crashed")}


def sample_efficiency(expert: torch.nn.Module, demo_episodes: Sequence[int], repeats: Sequence[int],
                      dagger_iterations: int = 4, dagger_episodes: int = 2, updates: int = 2000,
                      progress: bool = True) -> dict:
    """BC and DAgger from each number of expert demonstrations, for each repeat (its
    own torch seed and its own training seeds). DAgger starts from the same
    demonstrations and adds ``dagger_iterations`` rounds of ``dagger_episodes``
    student episodes labelled by the expert. Every student is scored with the
    evaluation protocol. Every fit takes ``updates`` gradient steps (fewer than a
    chapter's single students, so that a sweep's trainings stay within minutes; they run on both
    cores, :func:`lunarlab.workers.parallel_map`). Returns ``{"BC": array, "DAgger": array}`` of mean returns,
    shape (len(demo_episodes), len(repeats)), cached like any trained artifact."""
    import lunarlab.imitation as this_module

    from .artifacts import cached, fingerprint
    from .evaluate import evaluate

    def configs(n, r):
        base = ImitationConfig(demo_episodes=n, dagger_iterations=0, updates=updates, seed=r,
                               seed_offset=60_000 + 1_000 * r)
        return {"BC": base, "DAgger": dataclasses.replace(base, dagger_iterations=dagger_iterations,
                                                          dagger_episodes=dagger_episodes)}

    def score(job):           # one student: trained (and cached), then scored
        method, cfg = job
        return evaluate(load_student(METHODS[method](expert, cfg), cfg), method).mean

    def build(_):
        jobs = [(i, j, method, cfg) for i, n in enumerate(demo_episodes) for j, r in enumerate(repeats)
                for method, cfg in configs(n, r).items()]
        means = parallel_map(score, [job[2:] for job in jobs], desc="students" if progress else None)
        out = {m: [[0.0] * len(repeats) for _ in demo_episodes] for m in METHODS}
        for (i, j, method, _), mean in zip(jobs, means):
            out[method][i][j] = mean
        return out

    key = {"demo_episodes": list(demo_episodes), "repeats": list(repeats), "expert": fingerprint(expert),
           "dagger": [dagger_iterations, dagger_episodes], "updates": updates}
    result = cached("sample-efficiency", key, build, code=[this_module])
    return {m: np.array(result[m]) for m in METHODS}
