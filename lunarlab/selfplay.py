"""Self-play against earlier versions: a league, a gate, and a multi-objective loss.

One file, read top to bottom:

1. :class:`SelfPlayConfig` holds every hyperparameter and every switch the
   ablations turn off, checked when it is built;
2. :data:`TRAINING_CONDITIONS` and :func:`draw_condition` state the training
   distribution of physical conditions (wind, gravity, a push at reset);
3. :class:`SelfPlayNet` is the agent: the DAgger student's policy and a critic
   started from the expert's Q-network;
4. :func:`play` flies agents on given (seed, condition) pairs and
   :func:`beats` says who won; :func:`pfsp_weights` picks opponents;
5. :func:`safety_cost` and :func:`multi_objective_loss` are the enhanced
   reward and the loss, term by term;
6. :func:`train_selfplay` runs the generations: play against league members,
   learn, gate, join the league;
7. :func:`load_selfplay` returns the trained agent through the on-disk cache.

**What "beats" means in a one-player world.** Two agents fly the same seed
(same terrain, same initial shove) under the same condition (same wind,
gravity, push); the one with the higher return wins. A tie is no win for
either side.

**The value the TD term learns.** The DAgger student's outputs are logits,
not Q-values, so they cannot be bootstrapped from. The agent is therefore two
networks: the student's ``policy`` (logits; it flies, greedy action = argmax)
and a ``critic`` of Q-values started as a copy of the expert's Q-network. The
TD term (Double DQN's n-step target, on the enhanced reward, under the
training conditions) trains the critic only. The policy learns from the
critic by a cross-entropy toward the critic's greedy action on the states the
learner itself visited ("critic" in the loss: DAgger with a teacher that keeps
learning), held near where it started by the cross-entropy toward the
expert's own labelled states and the KL term toward the previous accepted
generation. Generation 0 flies exactly like the DAgger student.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import Any, Mapping, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from . import envs as _envs
from .dqn import NStepWriter, ReplayBuffer, double_dqn_target
from .envs import DEV_SEEDS, N_ACTIONS, TRAIN_SEED_LIMIT, VALIDATION_SEEDS, Perturbation, make_env
from .imitation import demonstrations
from .nets import PolicyNet
from .progress import progress_bar
from .rollout import run_episodes
from .workers import cpu_seconds, parallel_map

OPPONENT_SELECTION = ("pfsp", "uniform", "last")
CONDITION_KINDS = ("nominal", "wind", "gravity", "push")
LOSS_TERMS = ("td", "critic", "cross-entropy", "kl", "safety", "entropy")
GATE_SEEDS = DEV_SEEDS[900:960]    # the gate's paired seeds: development seeds no benchmark row uses
MATCH_SEEDS = DEV_SEEDS[960:1000]  # the league's win-rate matrix


# ----------------------------------------------------------------- the config

@dataclasses.dataclass(frozen=True)
class SelfPlayConfig:
    """Every hyperparameter of self-play; each component has its own switch."""

    seed: int = 0                       # training seed: torch init, episode seeds, sampling
    generations: int = 6                # candidates trained (each one meets the gate)
    steps_per_generation: int = 25_000  # learner env steps per generation
    n_envs: int = 8                     # learner environments in lockstep
    # competition
    league: bool = True                 # False: no opponents, no win bonus, no competitive curriculum
    opponents: str = "pfsp"             # "pfsp", "uniform" or "last" (the latest league member)
    curriculum: bool = True             # condition kinds weighted by how often the learner loses there
    episodes_per_round: int = 32        # episodes planned (and their opponents flown) at a time
    # enhanced reward
    win_bonus: float = 5.0              # + on a won episode, - on a lost one (0: off)
    safety_cost: float = 1.0            # weight of the per-step safety cost (0: off)
    # multi-objective loss
    td_weight: float = 1.0              # the critic's TD loss (it touches the critic only)
    critic_weight: float = 0.1          # policy: cross-entropy toward the critic's greedy action
    ce_weight: float = 0.5              # policy: cross-entropy toward the expert's labels
    kl_weight: float = 0.5              # policy: KL to the previous accepted generation
    safety_weight: float = 0.3
    entropy_weight: float = 0.01
    danger_steps: int = 10              # actions this close before a crash count as catastrophic
    # gate
    gate: bool = True                   # False: every candidate joins the league
    gate_share: float = 0.55            # share of paired gate seeds the candidate must win
    reset_on_reject: bool = True        # a rejected candidate's policy goes back to the champion's
    # learning
    gamma: float = 0.99
    n_step: int = 3
    lr: float = 1e-4                    # the policy's learning rate
    critic_lr: float = 2e-5             # the critic's: slow, so its ranking of actions survives new rewards
    batch_size: int = 128
    ce_batch_size: int = 128
    train_frequency: int = 4            # env steps per gradient step
    buffer_size: int = 100_000
    tau: float = 0.005                  # Polyak rate of the target network
    epsilon: float = 0.05               # random actions while the learner collects
    max_grad_norm: float = 10.0
    demo_episodes: int = 10             # the expert's own episodes behind the cross-entropy term
    demo_seed_offset: int = 80_000      # training seeds of those episodes

    def __post_init__(self):
        def need(ok: bool, name: str, allowed: str):
            if not ok:
                raise ValueError(f"SelfPlayConfig.{name}={getattr(self, name)!r} is invalid: {allowed}")

        for name in ("seed", "generations", "steps_per_generation", "n_envs", "episodes_per_round",
                     "n_step", "batch_size", "ce_batch_size", "train_frequency", "buffer_size",
                     "demo_episodes", "danger_steps"):
            v = getattr(self, name)
            low = 0 if name == "seed" else 1
            need(isinstance(v, int) and not isinstance(v, bool) and v >= low, name,
                 f"must be an integer >= {low}")
        _envs.check_training_seed(self.seed)
        _envs.check_training_seed(self.demo_seed_offset)
        _envs.check_training_seed(self.demo_seed_offset + self.demo_episodes - 1)
        for name in ("league", "curriculum", "gate", "reset_on_reject"):
            need(isinstance(getattr(self, name), bool), name, "must be True or False")
        need(self.opponents in OPPONENT_SELECTION, "opponents", f"allowed are {OPPONENT_SELECTION}")
        for name in ("win_bonus", "safety_cost", "td_weight", "critic_weight", "ce_weight", "kl_weight",
                     "safety_weight", "entropy_weight"):
            v = getattr(self, name)
            need(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0, name, "must be a number >= 0")
        need(0.5 <= self.gate_share <= 1.0, "gate_share", "must lie in [0.5, 1]")
        need(0.0 <= self.gamma < 1.0, "gamma", "must lie in [0, 1)")
        need(math.isfinite(self.lr) and self.lr > 0, "lr", "must be > 0")
        need(math.isfinite(self.critic_lr) and self.critic_lr > 0, "critic_lr", "must be > 0")
        need(0.0 < self.tau <= 1.0, "tau", "must lie in (0, 1]")
        need(0.0 <= self.epsilon < 1.0, "epsilon", "must lie in [0, 1)")
        need(self.max_grad_norm > 0, "max_grad_norm", "must be > 0")
        need(self.buffer_size >= self.batch_size, "buffer_size", f"must be >= batch_size={self.batch_size}")

    def without(self, component: str) -> "SelfPlayConfig":
        """This config with one component switched off (the ablation rows)."""
        if component not in ABLATIONS:
            raise ValueError(f"unknown component {component!r}: one of {list(ABLATIONS)}")
        return dataclasses.replace(self, **ABLATIONS[component])


ABLATIONS = {
    "competition": {"league": False},
    "pfsp (last version only)": {"opponents": "last"},
    "pfsp (uniform)": {"opponents": "uniform"},
    "curriculum": {"curriculum": False},
    "win bonus": {"win_bonus": 0.0},
    "safety cost": {"safety_cost": 0.0},
    "td loss": {"td_weight": 0.0},
    "critic loss": {"critic_weight": 0.0},
    "cross-entropy loss": {"ce_weight": 0.0},
    "kl loss": {"kl_weight": 0.0},
    "safety loss": {"safety_weight": 0.0},
    "entropy bonus": {"entropy_weight": 0.0},
    "gate": {"gate": False},
    "kl and gate": {"kl_weight": 0.0, "gate": False, "reset_on_reject": False},
}


# ------------------------------------------------------------ the training conditions

# The training distribution: each episode draws a kind, then its strength uniformly
# in the range. Outside it, in the robustness suite: wind 15 with turbulence 1.5,
# and gravity -7.
TRAINING_CONDITIONS = {
    "nominal": {},
    "wind": {"wind_power": (0.0, 10.0), "turbulence_power": (0.0, 1.0)},
    "gravity": {"gravity": (-11.5, -8.5)},
    "push": {"push": (0.5, 3.0)},
}


def draw_condition(kind: str, rng: np.random.Generator) -> Perturbation:
    """One condition of ``kind`` from the training distribution."""
    if kind not in TRAINING_CONDITIONS:
        raise ValueError(f"unknown condition kind {kind!r}: one of {list(TRAINING_CONDITIONS)}")
    values = {name: float(rng.uniform(lo, hi)) for name, (lo, hi) in TRAINING_CONDITIONS[kind].items()}
    return Perturbation(**values)


def in_training_distribution(p: Perturbation) -> bool:
    """Whether ``p`` is a condition the training distribution can draw."""
    p = Perturbation.from_any(p)
    base = Perturbation()
    for ranges in TRAINING_CONDITIONS.values():
        ok = True
        for name in ("gravity", "wind_power", "turbulence_power", "push"):
            value = getattr(p, name)
            if name in ranges:
                lo, hi = ranges[name]
                ok &= lo <= value <= hi
            else:
                ok &= value == getattr(base, name)
        if ok:
            return True
    return False


# ------------------------------------------------------------ the agent

class SelfPlayNet(nn.Module):
    """The self-play agent: a policy that flies and a critic that learns values.

    ``policy`` is a :class:`PolicyNet` of logits (started from the DAgger
    student), ``critic`` a :class:`PolicyNet` of Q-values (started from the
    expert). ``forward`` returns the policy's logits, so the agent plugs into
    every rollout and evaluation like any other.
    """

    def __init__(self, policy: PolicyNet, critic: PolicyNet):
        super().__init__()
        self.policy, self.critic = policy, critic

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.policy(obs)


def make_agent(hidden: Sequence[int] = (128, 128)) -> SelfPlayNet:
    """An untrained agent of the right shape, to load a state dict into."""
    return SelfPlayNet(PolicyNet(hidden), PolicyNet(hidden))


def load_agent(state_dict: dict) -> SelfPlayNet:
    hidden = tuple(int(state_dict[k].shape[0]) for k in sorted(state_dict)
                   if k.startswith("policy.body.") and k.endswith(".weight"))[:-1]
    net = make_agent(hidden)
    net.load_state_dict(state_dict)
    return net.eval()


# ------------------------------------------------------------ matches

def play(agent, seeds: Sequence[int], conditions: Sequence[Perturbation]) -> np.ndarray:
    """Greedy returns of ``agent``, one episode per (seed, condition) pair, all in lockstep.
    Each return is summed in step order, as the learner sums its own."""
    if len(seeds) != len(conditions) or not len(seeds):
        raise ValueError(f"need as many conditions as seeds (and at least one), got "
                         f"{len(seeds)} seeds and {len(conditions)} conditions")
    return np.array([sum(e.rewards.tolist(), 0.0) for e in run_episodes(agent, seeds, list(conditions))])


def beats(returns_a: np.ndarray, returns_b: np.ndarray) -> np.ndarray:
    """Per paired episode, whether A won: a strictly higher return on the same seed and condition."""
    return np.asarray(returns_a) > np.asarray(returns_b)


def win_rate_matrix(returns: np.ndarray) -> np.ndarray:
    """``returns`` (agents x paired episodes) -> share of episodes where row beats column."""
    returns = np.asarray(returns)
    return (returns[:, None, :] > returns[None, :, :]).mean(axis=2)


def pfsp_weights(win_rates: Sequence[float], mode: str = "pfsp") -> np.ndarray:
    """Sampling probabilities over opponents from the learner's win rate against each.

    "pfsp" weights ``p * (1 - p)`` (plus a small floor): most mass on opponents
    beaten about half the time, where a match says the most; "uniform" gives
    all the same; "last" only the latest.
    """
    p = np.asarray(win_rates, dtype=float)
    if p.ndim != 1 or not len(p):
        raise ValueError("need the win rate against at least one opponent")
    if mode not in OPPONENT_SELECTION:
        raise ValueError(f"unknown opponent selection {mode!r}: one of {OPPONENT_SELECTION}")
    if mode == "uniform":
        w = np.ones_like(p)
    elif mode == "last":
        w = np.zeros_like(p)
        w[-1] = 1.0
    else:
        w = p * (1.0 - p) + 0.02
    return w / w.sum()


# ------------------------------------------------------------ reward and loss

def safety_cost(next_obs: np.ndarray) -> np.ndarray:
    """Per step, how close the lander is to catastrophe, read from the two
    quantities behind the environment's speed and tilt shaping: the speed
    beyond 0.5 while the lander is low (y < 0.5), plus the tilt beyond 0.4 rad."""
    obs = np.atleast_2d(np.asarray(next_obs, dtype=np.float64))
    speed = np.hypot(obs[:, 2], obs[:, 3])
    low = obs[:, 1] < 0.5
    return low * np.maximum(speed - 0.5, 0.0) + np.maximum(np.abs(obs[:, 4]) - 0.4, 0.0)


def kl_to_previous(previous_logits: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
    """Mean over states of KL(previous || current) between the two softmax policies:
    large where the current policy drops actions the previous one took."""
    log_prev = F.log_softmax(previous_logits, dim=1)
    return (log_prev.exp() * (log_prev - F.log_softmax(logits, dim=1))).sum(dim=1).mean()


def multi_objective_loss(net: SelfPlayNet, target: SelfPlayNet, previous: SelfPlayNet, batch, demo,
                         cfg: SelfPlayConfig) -> tuple[torch.Tensor, dict[str, float]]:
    """The weighted sum of the six terms, and each term's value (for the history).

    ``batch``: replayed transitions (obs, action, n-step return, next obs, done,
    discount, danger); ``demo``: expert-labelled states (obs, action).
    """
    obs, action, ret, next_obs, done, discount, danger = batch
    # TD (critic only): Double DQN, the online critic picks a', the target critic scores it
    q_all = net.critic(obs)
    q = q_all.gather(1, action.unsqueeze(1)).squeeze(1)
    with torch.no_grad():
        y = double_dqn_target(ret, net.critic(next_obs), target.critic(next_obs), done, discount)
    td = F.mse_loss(q, y)
    # the policy learns the critic's greedy action on the learner's own states
    logits = net.policy(obs)
    critic_ce = F.cross_entropy(logits, q_all.detach().argmax(dim=1))
    # imitation: cross-entropy toward the expert's labels on its own states
    ce = F.cross_entropy(net.policy(demo[0]), demo[1])
    # KL(previous || current) on the replayed states
    with torch.no_grad():
        previous_logits = previous.policy(obs)
    kl = kl_to_previous(previous_logits, logits)
    # safety: lower the probability of the actions taken just before a crash
    log_pi = F.log_softmax(logits, dim=1)
    pi = log_pi.exp()
    p_taken = pi.gather(1, action.unsqueeze(1)).squeeze(1)
    safety = (p_taken * danger).sum() / danger.sum().clamp(min=1.0)
    entropy = -(pi * log_pi).sum(dim=1).mean()
    loss = (cfg.td_weight * td + cfg.critic_weight * critic_ce + cfg.ce_weight * ce + cfg.kl_weight * kl
            + cfg.safety_weight * safety - cfg.entropy_weight * entropy)
    terms = {"td": td.item(), "critic": critic_ce.item(), "cross-entropy": ce.item(), "kl": kl.item(),
             "safety": safety.item(), "entropy": entropy.item()}
    return loss, terms


class _Buffer(ReplayBuffer):
    """The DQN replay buffer plus a 'danger' flag per transition and a log of
    where each environment's transitions went (to flag the steps before a crash)."""

    def __init__(self, size: int, rng: np.random.Generator):
        super().__init__(size, rng)
        self.danger = np.zeros(size, np.float32)
        self.log: list[int] | None = None

    def add(self, *transition):
        self.danger[self.pos] = 0.0
        if self.log is not None:
            self.log.append(self.pos)
        super().add(*transition)

    def sample(self, batch: int):
        idx = self.rng.integers(0, len(self), size=batch)
        arrays = (self.obs, self.action, self.ret, self.next_obs, self.done, self.discount, self.danger)
        return tuple(torch.from_numpy(a[idx]) for a in arrays)


# ------------------------------------------------------------ training

def train_selfplay(start: nn.Module, expert: nn.Module, config: SelfPlayConfig = SelfPlayConfig(),
                   progress: bool = True) -> dict:
    """Self-play from ``start`` (the DAgger student); returns a torch.save-able artifact:
    the champion's state dict, every league member's, the history and the config."""
    cfg = config
    cpu0 = cpu_seconds()
    rng = np.random.default_rng(cfg.seed)
    torch.manual_seed(cfg.seed)

    # --- the start: student logits + a value head copied from the expert
    demo = demonstrations(expert, range(cfg.demo_seed_offset, cfg.demo_seed_offset + cfg.demo_episodes))
    net = SelfPlayNet(copy.deepcopy(start), copy.deepcopy(expert)).train()
    target = copy.deepcopy(net).eval()
    optimizer = torch.optim.Adam([{"params": net.policy.parameters(), "lr": cfg.lr},
                                  {"params": net.critic.parameters(), "lr": cfg.critic_lr}])
    demo_obs, demo_act = torch.from_numpy(demo.observations), torch.from_numpy(demo.actions).long()

    def frozen(module):
        return copy.deepcopy(module).eval()

    league = [frozen(net)]                              # generation 0: the start itself
    champion = league[0]
    gate_rng = np.random.default_rng(12345)             # the gate's conditions, the same every time
    gate_conditions = [draw_condition(CONDITION_KINDS[i % 4], gate_rng) for i in range(len(GATE_SEEDS))]
    champion_gate = play(champion, GATE_SEEDS, gate_conditions)
    # match record: per league member, recent results (1 win, 0 loss) of the learner against it
    record: list[list[float]] = [[]]
    kind_losses = {k: [] for k in CONDITION_KINDS}

    history: dict[str, Any] = {
        "demo_states": len(demo), "loss_steps": [], **{f"loss {t}": [] for t in LOSS_TERMS},
        "generation": [0], "gate_share": [float("nan")], "accepted": [True],
        "gate_mean": [float(champion_gate.mean())], "validation_mean": [],
        "opponent_counts": [], "kind_counts": [], "episode_returns": [], "episode_wins": []}
    history["validation_mean"].append(float(play(champion, VALIDATION_SEEDS, [Perturbation()] * len(VALIDATION_SEEDS)).mean()))

    buffer = _Buffer(cfg.buffer_size, rng)
    writers = [NStepWriter(buffer, cfg.n_step, cfg.gamma) for _ in range(cfg.n_envs)]
    queue: list[dict] = []

    def win_rate(i: int) -> float:
        recent = record[i][-50:]
        return float(np.mean(recent)) if recent else 0.5

    def plan_round(counts_opp, counts_kind):
        """Draw the next episodes: seed, condition, opponent; fly the opponents on them."""
        if cfg.curriculum and cfg.league:
            loss = np.array([np.mean(kind_losses[k][-50:]) if kind_losses[k] else 0.5 for k in CONDITION_KINDS])
            kind_p = (loss + 0.1) / (loss + 0.1).sum()
        else:
            kind_p = np.full(len(CONDITION_KINDS), 1 / len(CONDITION_KINDS))
        kinds = rng.choice(len(CONDITION_KINDS), size=cfg.episodes_per_round, p=kind_p)
        seeds = rng.integers(0, TRAIN_SEED_LIMIT, size=cfg.episodes_per_round)
        conditions = [draw_condition(CONDITION_KINDS[k], rng) for k in kinds]
        episodes = [{"seed": int(s), "condition": c, "kind": CONDITION_KINDS[k], "opponent": None,
                     "opponent_return": None} for s, c, k in zip(seeds, conditions, kinds)]
        for k in kinds:
            counts_kind[k] += 1
        if cfg.league:
            probs = pfsp_weights([win_rate(i) for i in range(len(league))], cfg.opponents)
            chosen = rng.choice(len(league), size=len(episodes), p=probs)
            for i in np.unique(chosen):
                idx = np.flatnonzero(chosen == i)
                rets = play(league[i], [episodes[j]["seed"] for j in idx],
                            [episodes[j]["condition"] for j in idx])
                for j, r in zip(idx, rets):
                    episodes[j]["opponent"], episodes[j]["opponent_return"] = int(i), float(r)
                counts_opp[i] += len(idx)
        queue.extend(episodes)

    def start_episode(i, counts_opp, counts_kind):
        if not queue:
            plan_round(counts_opp, counts_kind)
        ep = queue.pop(0)
        envs[i] = make_env(ep["condition"])
        current[i] = {**ep, "return": 0.0, "positions": []}
        return envs[i].reset(seed=ep["seed"])[0]

    envs: list = [None] * cfg.n_envs
    current: list[dict] = [{} for _ in range(cfg.n_envs)]
    total = cfg.generations * cfg.steps_per_generation
    bar = progress_bar(total=total, desc="self-play", unit="step", unit_scale=True, disable=not progress)
    step, grad_steps, budget = 0, 0, 0.0
    sums = {t: 0.0 for t in LOSS_TERMS}
    n_sums = 0

    for generation in range(1, cfg.generations + 1):
        counts_opp = np.zeros(len(league), int)
        counts_kind = np.zeros(len(CONDITION_KINDS), int)
        queue.clear()
        obs = np.stack([start_episode(i, counts_opp, counts_kind) for i in range(cfg.n_envs)]).astype(np.float32)
        for w in writers:
            w.pending.clear()
        gen_start, gen_end = step, generation * cfg.steps_per_generation
        while step < gen_end:
            # --- act: greedy with a little epsilon
            with torch.no_grad():
                actions = net.policy(torch.from_numpy(obs)).argmax(dim=1).numpy()
            explore = rng.random(cfg.n_envs) < cfg.epsilon
            actions = np.where(explore, rng.integers(N_ACTIONS, size=cfg.n_envs), actions)
            # --- step, with the enhanced reward
            for i in range(cfg.n_envs):
                next_o, r, term, trunc, _ = envs[i].step(int(actions[i]))
                ep = current[i]
                ep["return"] += r
                shaped = r - cfg.safety_cost * float(safety_cost(next_o)[0])
                won = None
                if (term or trunc) and ep["opponent"] is not None:
                    won = ep["return"] > ep["opponent_return"]
                    lost = ep["return"] < ep["opponent_return"]
                    shaped += cfg.win_bonus * (float(won) - float(lost))
                buffer.log = ep["positions"]
                writers[i].step(obs[i].copy(), int(actions[i]), shaped, next_o, term, trunc)
                buffer.log = None
                if term or trunc:
                    if term and r <= -100:  # a crash: flag the last actions as catastrophic
                        buffer.danger[ep["positions"][-cfg.danger_steps:]] = 1.0
                    history["episode_returns"].append(float(ep["return"]))
                    if won is not None:
                        record[ep["opponent"]].append(float(won))
                        kind_losses[ep["kind"]].append(float(not won))
                        history["episode_wins"].append(float(won))
                    envs[i].close()
                    next_o = start_episode(i, counts_opp, counts_kind)
                obs[i] = next_o
            step += cfg.n_envs
            bar.update(cfg.n_envs)
            # --- learn
            if len(buffer) >= 2_000:
                budget += cfg.n_envs / cfg.train_frequency
                # both learning rates fall to 0 along a cosine within each generation, so that
                # every candidate is a settled fit, not wherever the last minibatch left it
                frac = (step - gen_start) / (gen_end - gen_start)
                for group, base in zip(optimizer.param_groups, (cfg.lr, cfg.critic_lr)):
                    group["lr"] = 0.5 * base * (1 + math.cos(math.pi * frac))
                while budget >= 1.0:
                    budget -= 1.0
                    pick = torch.from_numpy(rng.integers(0, len(demo_obs), size=cfg.ce_batch_size))
                    loss, terms = multi_objective_loss(net, target, champion, buffer.sample(cfg.batch_size),
                                                       (demo_obs[pick], demo_act[pick]), cfg)
                    optimizer.zero_grad(set_to_none=True)
                    loss.backward()
                    nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm)
                    optimizer.step()
                    with torch.no_grad():
                        torch._foreach_lerp_(list(target.parameters()), list(net.parameters()), cfg.tau)
                    grad_steps += 1
                    for t in LOSS_TERMS:
                        sums[t] += terms[t]
                    n_sums += 1
                    if n_sums == 250:
                        history["loss_steps"].append(step)
                        for t in LOSS_TERMS:
                            history[f"loss {t}"].append(sums[t] / n_sums)
                            sums[t] = 0.0
                        n_sums = 0
        for env in envs:
            env.close()
        # --- the gate: the candidate joins the league if it beats the champion often enough
        candidate = frozen(net)
        cand_gate = play(candidate, GATE_SEEDS, gate_conditions)
        share = float(beats(cand_gate, champion_gate).mean())
        accepted = (not cfg.gate) or share >= cfg.gate_share
        history["generation"].append(generation)
        history["gate_share"].append(share)
        history["accepted"].append(bool(accepted))
        history["gate_mean"].append(float(cand_gate.mean()))
        history["validation_mean"].append(float(play(candidate, VALIDATION_SEEDS,
                                                     [Perturbation()] * len(VALIDATION_SEEDS)).mean()))
        history["opponent_counts"].append([int(c) for c in counts_opp])
        history["kind_counts"].append([int(c) for c in counts_kind])
        if accepted:
            league.append(candidate)
            record.append([])
            champion, champion_gate = candidate, cand_gate
        elif cfg.reset_on_reject:  # back to the champion's policy; the critic keeps what it learned
            net.policy.load_state_dict(champion.policy.state_dict())
        bar.set_postfix({"gen": generation, "gate": f"{share:.2f}", "league": len(league)}, refresh=False)
    bar.close()

    match_rng = np.random.default_rng(54321)
    match_conditions = [draw_condition(CONDITION_KINDS[i % 4], match_rng) for i in range(len(MATCH_SEEDS))]
    match_returns = np.stack([play(member, MATCH_SEEDS, match_conditions) for member in league])
    history.update(env_steps=step, grad_steps=grad_steps, cpu_seconds=cpu_seconds() - cpu0,
                   league_size=len(league), win_rate_matrix=win_rate_matrix(match_returns).tolist(),
                   match_means=match_returns.mean(axis=1).tolist())
    return {"state_dict": champion.state_dict(), "league": [m.state_dict() for m in league],
            "history": history, "config": dataclasses.asdict(cfg)}


# ------------------------------------------------------------ the cached agent

def load_selfplay(start: nn.Module, expert: nn.Module, config: SelfPlayConfig = SelfPlayConfig(),
                  progress: bool = True) -> tuple[SelfPlayNet, dict, list[SelfPlayNet]]:
    """The trained champion (eval mode), its history and its league, through the cache.

    The key holds the config, this module's source and fingerprints of the start
    network and of the expert.
    """
    import lunarlab.selfplay as this_module
    from . import dqn, imitation
    from .artifacts import cached, fingerprint

    key = {"config": dataclasses.asdict(config), "start": fingerprint(start), "expert": fingerprint(expert)}
    artifact = cached("selfplay", key, lambda _: train_selfplay(start, expert, config, progress),
                      code=[this_module, dqn, imitation])
    league = [load_agent(sd) for sd in artifact["league"]]
    return load_agent(artifact["state_dict"]), artifact["history"], league


def load_selfplays(start: nn.Module, expert: nn.Module, configs: Mapping[str, SelfPlayConfig],
                   progress: bool = True) -> dict[str, tuple[SelfPlayNet, dict, list[SelfPlayNet]]]:
    """:func:`load_selfplay` for each named config. The runs not in the cache are trained
    two at a time, one per core (:func:`lunarlab.workers.parallel_map`; a worker draws no
    bars, the parent counts the runs); each run seeds itself, so it comes out the same as alone."""
    runs = parallel_map(lambda c: load_selfplay(start, expert, c, progress), list(configs.values()),
                        desc="self-play runs" if progress else None)
    return dict(zip(configs, runs))


def course_agent(name: str, load, progress: bool = True) -> dict:
    """The registry's hook (``lunarlab.agents``): chapter 6's self-play agent, from the
    DAgger student and the expert that ``load`` (the registry's loader) gives."""
    from .artifacts import fingerprint

    if name != "selfplay":
        raise ValueError(f"lunarlab.selfplay provides the agent 'selfplay', not {name!r}")
    expert, start = load("expert", progress).policy, load("dagger", progress).policy
    agent, history, _ = load_selfplay(start, expert, SelfPlayConfig(), progress=progress)
    return {"policy": agent, "fingerprint": fingerprint(agent),
            "cost": {"env_steps": int(history["env_steps"]), "expert_labels": int(history["demo_states"]),
                     "simulated_steps": 0, "minutes": float(history["cpu_seconds"]) / 60,
                     "upstream": ["dagger", "expert"]}}
