"""Double DQN on LunarLander: the expert every later chapter imitates.

One file, read top to bottom:

1. :class:`DQNConfig` holds every hyperparameter, checked when it is built;
2. :func:`double_dqn_target` is the learning target, a small pure function;
3. :class:`ReplayBuffer` stores n-step transitions in preallocated arrays;
4. :func:`train_dqn` runs a few environments in lockstep, explores with an
   annealed epsilon-greedy policy, learns from replayed minibatches, and keeps
   the checkpoint that scores best on the validation seeds;
5. :func:`load_expert` returns the trained expert through the on-disk cache.

Design choices (what each one buys is measured in ``benchmarks/``):

* **Double DQN**: the online network picks the next action, the target network
  scores it, which removes most of the max-operator's overestimation.
* **n-step returns**: rewards of ``n_step`` real steps before bootstrapping, so
  the +100 for coming to rest travels back to the approach faster.
* **Time limits are not terminal**: an episode cut off after 1000 steps is
  bootstrapped from its last state; only crashes and landings stop the sum.
* **Lockstep environments**: one batched forward pass acts for all of them.
* **Squared error, not Huber**: the lander is paid +100 only after sitting still
  for about 25 steps, and nothing in the observation shows how long it has sat.
  The targets of a resting state are therefore 0 most of the time and 100 now
  and then. The squared error fits their mean (about 80); the Huber loss,
  whose gradient is the same for every error beyond 1, settles where the
  rare large targets' pull balances the many small ones (about 4). An expert
  that values rest that little fidgets on the ground until the time limit.
* **Checkpoint selection on validation seeds** (never the evaluation seeds), over
  the whole budget. Early stopping (``patience``: end once that many validations
  in a row have not beaten the best) is there but off: mid-training validations
  swing by more than a hundred points between checkpoints while the agent still
  improves. Read off five full runs (training seeds 0-4), a patience of 4
  validations would have stopped three on a checkpoint 50 to 113 points below
  the run's best, and a patience of 8 one of them. With it on, the schedules (epsilon, learning rate) stay those
  of ``total_steps``, so a run that stops early is the first part of the full
  run, step for step.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import Any

import numpy as np
import torch
from torch import nn

from .envs import N_ACTIONS, OBS_DIM, TRAIN_SEED_LIMIT, VALIDATION_SEEDS, check_training_seed, make_env
from .nets import PolicyNet
from .evaluate import evaluate
from .progress import progress_bar
from .workers import cpu_seconds

LR_SCHEDULES = ("constant", "linear", "cosine")
LOSSES = ("huber", "mse")
SELECT_BY = ("mean", "mean_minus_std", "last")


# ----------------------------------------------------------------- the config

@dataclasses.dataclass(frozen=True)
class DQNConfig:
    """Every hyperparameter of the expert. Steps count environment steps summed over all envs."""

    seed: int = 0                       # training seed, in [0, 100000)
    total_steps: int = 1_000_000        # environment steps, all envs together
    n_envs: int = 8                     # environments stepped in lockstep
    hidden: tuple[int, ...] = (128, 128)
    dueling: bool = False               # False: a plain PolicyNet (loadable by every chapter)
    gamma: float = 0.99
    n_step: int = 3
    buffer_size: int = 200_000
    batch_size: int = 128
    learning_starts: int = 10_000       # env steps of pure exploration before learning
    train_frequency: int = 4            # env steps per gradient step
    lr: float = 6e-4
    lr_final: float = 5e-5              # end of the schedule ("constant" ignores it)
    lr_schedule: str = "linear"
    adam_eps: float = 1e-5
    loss: str = "mse"                   # "huber" estimates something like a median, see the docstring
    max_grad_norm: float = 10.0
    tau: float = 0.005                  # target net <- tau * online + (1 - tau) * target
    target_update_every: int = 1        # gradient steps between target updates
    eps_start: float = 1.0
    eps_end: float = 0.01
    eps_fraction: float = 0.12          # share of total_steps over which epsilon anneals
    eval_every: int = 25_000            # env steps between validation runs
    eval_start: int = 300_000           # first validation run
    select_by: str = "mean_minus_std"   # how validation picks the checkpoint
    patience: int | None = None         # stop after this many validations in a row without a new best (off)
    double: bool = True                 # False: vanilla DQN target (max over the target net)
    truncation_is_terminal: bool = False  # True: the classic bug (time-limit cuts end the sum)

    def __post_init__(self):
        def need(ok: bool, name: str, allowed: str):
            if not ok:
                raise ValueError(f"DQNConfig.{name}={getattr(self, name)!r} is invalid: {allowed}")

        def positive_int(name: str):
            v = getattr(self, name)
            need(isinstance(v, int) and not isinstance(v, bool) and v >= 1, name, "must be an integer >= 1")

        if not isinstance(self.seed, int) or isinstance(self.seed, bool):
            raise ValueError(f"DQNConfig.seed={self.seed!r} is invalid: must be an integer")
        check_training_seed(self.seed)
        for name in ("total_steps", "n_envs", "n_step", "buffer_size", "batch_size",
                     "train_frequency", "target_update_every", "eval_every"):
            positive_int(name)
        for name in ("learning_starts", "eval_start"):
            v = getattr(self, name)
            need(isinstance(v, int) and v >= 0, name, "must be an integer >= 0")
        hidden = self.hidden
        need(isinstance(hidden, (tuple, list)) and len(hidden) > 0
             and all(isinstance(h, int) and h >= 1 for h in hidden), "hidden",
             "must be a non-empty tuple of positive layer widths, e.g. (128, 128)")
        object.__setattr__(self, "hidden", tuple(hidden))
        need(0.0 <= self.gamma < 1.0, "gamma", "must lie in [0, 1)")
        need(self.buffer_size >= self.batch_size, "buffer_size",
             f"must be at least batch_size={self.batch_size}")
        need(math.isfinite(self.lr) and self.lr > 0, "lr", "the learning rate must be > 0")
        need(math.isfinite(self.lr_final) and 0 < self.lr_final <= self.lr, "lr_final",
             f"must lie in (0, lr={self.lr}]")
        need(self.lr_schedule in LR_SCHEDULES, "lr_schedule", f"allowed are {LR_SCHEDULES}")
        need(self.adam_eps > 0, "adam_eps", "must be > 0")
        need(self.loss in LOSSES, "loss", f"allowed are {LOSSES}")
        need(self.max_grad_norm > 0, "max_grad_norm", "must be > 0 (use math.inf for no clipping)")
        need(0.0 < self.tau <= 1.0, "tau", "must lie in (0, 1]; 1 is a hard copy")
        need(0.0 <= self.eps_end <= self.eps_start <= 1.0, "eps_end",
             f"need 0 <= eps_end <= eps_start={self.eps_start} <= 1")
        need(0.0 < self.eps_fraction <= 1.0, "eps_fraction", "must lie in (0, 1]")
        need(self.select_by in SELECT_BY, "select_by", f"allowed are {SELECT_BY}")
        need(self.patience is None or (isinstance(self.patience, int) and not isinstance(self.patience, bool)
                                       and self.patience >= 1), "patience",
             "must be None (train all total_steps) or an integer >= 1")
        need(self.patience is None or self.select_by != "last", "patience",
             'must be None with select_by="last" (no best checkpoint to wait for)')
        need(self.learning_starts < self.total_steps, "learning_starts",
             f"must be smaller than total_steps={self.total_steps}")
        for name in ("dueling", "double", "truncation_is_terminal"):
            need(isinstance(getattr(self, name), bool), name, "must be True or False")

    def epsilon(self, step: int) -> float:
        """Exploration rate after ``step`` env steps: linear from eps_start to eps_end."""
        frac = min(1.0, step / (self.eps_fraction * self.total_steps))
        return self.eps_start + frac * (self.eps_end - self.eps_start)

    def learning_rate(self, step: int) -> float:
        """Learning rate after ``step`` env steps, following ``lr_schedule``."""
        frac = min(1.0, max(0.0, (step - self.learning_starts) / (self.total_steps - self.learning_starts)))
        if self.lr_schedule == "constant":
            return self.lr
        if self.lr_schedule == "linear":
            return self.lr + frac * (self.lr_final - self.lr)
        return self.lr_final + 0.5 * (self.lr - self.lr_final) * (1 + math.cos(math.pi * frac))


# ------------------------------------------------------------- the networks

class DuelingQNet(nn.Module):
    """Optional dueling head: Q = V + A - mean(A). Not loadable by PolicyNet."""

    def __init__(self, hidden=(128, 128), obs_dim: int = OBS_DIM, n_actions: int = N_ACTIONS):
        super().__init__()
        sizes = (obs_dim, *hidden)
        layers: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            layers += [nn.Linear(a, b), nn.ReLU()]
        self.body = nn.Sequential(*layers)
        self.value = nn.Linear(sizes[-1], 1)
        self.advantage = nn.Linear(sizes[-1], n_actions)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        h = self.body(obs)
        adv = self.advantage(h)
        return self.value(h) + adv - adv.mean(dim=1, keepdim=True)


def make_q_net(config: DQNConfig) -> nn.Module:
    return DuelingQNet(config.hidden) if config.dueling else PolicyNet(config.hidden)


def load_state(net: nn.Module, state_dict: dict) -> nn.Module:
    """``net.load_state_dict`` with a readable error when the architectures differ."""
    expected = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    found = {k: tuple(v.shape) for k, v in state_dict.items()}
    try:
        net.load_state_dict(state_dict)
    except RuntimeError as err:
        raise ValueError(
            f"the saved weights do not fit a {type(net).__name__}: expected parameter shapes "
            f"{expected}, found {found}. Build the network with the config the weights were "
            f"trained with, or retrain (load_expert(config, refresh=True))."
        ) from err
    return net


# ------------------------------------------------------------ the target

def double_dqn_target(rewards, next_q_online, next_q_target, dones, gamma):
    """y = r + gamma * (1 - done) * Q_target(s', argmax_a Q_online(s', a)).

    ``rewards`` and ``dones`` have shape (B,), the two Q tables (B, A); ``gamma``
    is a number or a (B,) tensor (gamma ** k for a k-step return). A terminal
    transition (done = 1) is not bootstrapped; a time-limit cut is not terminal.
    Works on torch tensors and numpy arrays alike.
    """
    if isinstance(next_q_online, torch.Tensor):
        best = next_q_online.argmax(dim=1, keepdim=True)
        next_value = next_q_target.gather(1, best).squeeze(1)
    else:
        next_q_online, next_q_target = np.asarray(next_q_online), np.asarray(next_q_target)
        best = next_q_online.argmax(axis=1)
        next_value = next_q_target[np.arange(len(best)), best]
        rewards, dones = np.asarray(rewards, dtype=float), np.asarray(dones, dtype=float)
    return rewards + gamma * (1.0 - dones) * next_value


# ------------------------------------------------------------ the replay buffer

class ReplayBuffer:
    """A ring of n-step transitions (s, a, R, s', done, gamma ** k) in numpy arrays."""

    def __init__(self, size: int, rng: np.random.Generator):
        self.size, self.rng = size, rng
        self.obs = np.zeros((size, OBS_DIM), np.float32)
        self.next_obs = np.zeros((size, OBS_DIM), np.float32)
        self.action = np.zeros(size, np.int64)
        self.ret = np.zeros(size, np.float32)
        self.done = np.zeros(size, np.float32)
        self.discount = np.zeros(size, np.float32)
        self.pos, self.full = 0, False

    def __len__(self) -> int:
        return self.size if self.full else self.pos

    def add(self, obs, action, ret, next_obs, done, discount):
        i = self.pos
        self.obs[i], self.action[i], self.ret[i] = obs, action, ret
        self.next_obs[i], self.done[i], self.discount[i] = next_obs, done, discount
        self.pos = (i + 1) % self.size
        self.full = self.full or self.pos == 0

    def sample(self, batch: int):
        idx = self.rng.integers(0, len(self), size=batch)
        return (torch.from_numpy(self.obs[idx]), torch.from_numpy(self.action[idx]),
                torch.from_numpy(self.ret[idx]), torch.from_numpy(self.next_obs[idx]),
                torch.from_numpy(self.done[idx]), torch.from_numpy(self.discount[idx]))


class NStepWriter:
    """Turns one env's steps into n-step transitions for the buffer.

    At an episode's end the pending steps are flushed with shorter returns:
    not bootstrapped after a landing or crash (done = 1), bootstrapped from the
    last observation after a time-limit cut (done = 0).
    """

    def __init__(self, buffer: ReplayBuffer, n: int, gamma: float, truncation_is_terminal: bool = False):
        self.buffer, self.n, self.gamma = buffer, n, gamma
        self.truncation_is_terminal = truncation_is_terminal
        self.pending: list[tuple[np.ndarray, int, float]] = []

    def _emit(self, next_obs, done: float):
        ret = 0.0
        for k, (_, _, r) in enumerate(self.pending):
            ret += self.gamma ** k * r
        obs, action, _ = self.pending.pop(0)
        self.buffer.add(obs, action, ret, next_obs, done, self.gamma ** (len(self.pending) + 1))

    def step(self, obs, action, reward, next_obs, terminated: bool, truncated: bool):
        self.pending.append((obs, action, reward))
        if terminated or truncated:
            done = float(terminated or (truncated and self.truncation_is_terminal))
            while self.pending:
                self._emit(next_obs, done)
        elif len(self.pending) == self.n:
            self._emit(next_obs, 0.0)


# ------------------------------------------------------------ training

def validation_score(net: nn.Module, select_by: str = "mean_minus_std") -> tuple[float, float, float]:
    """(score, mean, std) of greedy returns on the validation seeds."""
    result = evaluate(net, "validation", seeds=VALIDATION_SEEDS)
    mean, std = result.mean, result.std
    return (mean - std if select_by == "mean_minus_std" else mean), mean, std


def train_dqn(config: DQNConfig = DQNConfig(), progress: bool = True) -> dict:
    """Train the expert; return ``{"state_dict", "history", "config"}`` (torch.save-able)."""
    cfg = config
    rng = np.random.default_rng(cfg.seed)
    torch.manual_seed(cfg.seed)
    start_cpu = cpu_seconds()

    q_net = make_q_net(cfg)
    target_net = copy.deepcopy(q_net)
    for p in target_net.parameters():
        p.requires_grad_(False)
    optimizer = torch.optim.Adam(q_net.parameters(), lr=cfg.lr, eps=cfg.adam_eps)
    loss_fn = nn.SmoothL1Loss() if cfg.loss == "huber" else nn.MSELoss()
    online_params, target_params = list(q_net.parameters()), list(target_net.parameters())

    buffer = ReplayBuffer(cfg.buffer_size, rng)
    writers = [NStepWriter(buffer, cfg.n_step, cfg.gamma, cfg.truncation_is_terminal)
               for _ in range(cfg.n_envs)]
    envs = [make_env() for _ in range(cfg.n_envs)]

    def new_episode_seed() -> int:
        return int(rng.integers(0, TRAIN_SEED_LIMIT))

    obs = np.stack([env.reset(seed=new_episode_seed())[0] for env in envs]).astype(np.float32)
    ep_return = np.zeros(cfg.n_envs)

    history: dict[str, Any] = {"episode_returns": [], "episode_end_steps": [], "loss_steps": [],
                               "losses": [], "epsilon_steps": [], "epsilon": [], "val_steps": [],
                               "val_mean": [], "val_std": [], "val_score": []}
    best = {"score": -math.inf, "state": copy.deepcopy(q_net.state_dict()), "step": 0}
    step, grad_steps, update_budget, next_eval = 0, 0, 0.0, max(cfg.eval_start, cfg.eval_every)
    since_best = 0      # validations in a row without a new best (early stopping)
    loss_sum, loss_count = 0.0, 0
    bar = progress_bar(total=cfg.total_steps, disable=not progress, desc="DQN", unit="step", unit_scale=True)

    while step < cfg.total_steps:
        # --- act: epsilon-greedy, one batched forward pass for all envs
        eps = cfg.epsilon(step)
        with torch.no_grad():
            actions = q_net(torch.from_numpy(obs)).argmax(dim=1).numpy()
        explore = rng.random(cfg.n_envs) < eps
        actions = np.where(explore, rng.integers(N_ACTIONS, size=cfg.n_envs), actions)

        # --- step every env, write n-step transitions, reset finished episodes
        for i, env in enumerate(envs):
            next_o, r, term, trunc, _ = env.step(int(actions[i]))
            writers[i].step(obs[i].copy(), int(actions[i]), float(r), next_o, term, trunc)
            ep_return[i] += r
            if term or trunc:
                history["episode_returns"].append(float(ep_return[i]))
                history["episode_end_steps"].append(step + i + 1)
                ep_return[i] = 0.0
                next_o, _ = env.reset(seed=new_episode_seed())
            obs[i] = next_o
        step += cfg.n_envs
        bar.update(cfg.n_envs)

        # --- learn: one gradient step per train_frequency env steps
        if step >= cfg.learning_starts and len(buffer) >= cfg.batch_size:
            update_budget += cfg.n_envs / cfg.train_frequency
            lr = cfg.learning_rate(step)
            for group in optimizer.param_groups:
                group["lr"] = lr
            while update_budget >= 1.0:
                update_budget -= 1.0
                o, a, ret, next_o, done, discount = buffer.sample(cfg.batch_size)
                with torch.no_grad():
                    next_q_target = target_net(next_o)
                    # vanilla DQN is the same formula with the target net also choosing the action
                    next_q_choose = q_net(next_o) if cfg.double else next_q_target
                    target = double_dqn_target(ret, next_q_choose, next_q_target, done, discount)
                q = q_net(o).gather(1, a.unsqueeze(1)).squeeze(1)
                loss = loss_fn(q, target)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(online_params, cfg.max_grad_norm)
                optimizer.step()
                grad_steps += 1
                if grad_steps % cfg.target_update_every == 0:
                    with torch.no_grad():
                        # Polyak averaging, all tensors in one call
                        torch._foreach_lerp_(target_params, online_params, cfg.tau)
                loss_sum += loss.item()
                loss_count += 1
                if loss_count == 250:
                    history["loss_steps"].append(step)
                    history["losses"].append(loss_sum / loss_count)
                    loss_sum, loss_count = 0.0, 0

        # --- log: epsilon and the recent return, every 250 rounds
        if step % (cfg.n_envs * 250) == 0:
            history["epsilon_steps"].append(step)
            history["epsilon"].append(eps)
            recent = history["episode_returns"][-50:]
            if recent:
                post = {"ret50": f"{np.mean(recent):.0f}", "eps": f"{eps:.2f}"}
                if history["val_score"]:
                    post["val"] = f"{history['val_mean'][-1]:.0f}"
                bar.set_postfix(post, refresh=False)

        # --- validate and keep the best checkpoint
        if step >= next_eval or step >= cfg.total_steps:
            next_eval += cfg.eval_every
            q_net.eval()
            score, mean, std = validation_score(q_net, cfg.select_by)
            q_net.train()
            history["val_steps"].append(step)
            history["val_mean"].append(mean)
            history["val_std"].append(std)
            history["val_score"].append(score)
            if cfg.select_by == "last" or score > best["score"]:
                best = {"score": score, "state": copy.deepcopy(q_net.state_dict()), "step": step}
                since_best = 0
            else:
                since_best += 1
            if cfg.patience is not None and since_best >= cfg.patience:
                break           # early stopping: the best is `patience` validations old

    bar.close()
    for env in envs:
        env.close()
    history.update(env_steps=step, grad_steps=grad_steps, best_step=best["step"], stopped_early=step < cfg.total_steps,
                   best_score=float(best["score"]), cpu_seconds=cpu_seconds() - start_cpu)
    return {"state_dict": best["state"], "history": history, "config": dataclasses.asdict(cfg)}


# ------------------------------------------------------------ the cached expert

def load_expert(config: DQNConfig = DQNConfig(), refresh: bool = False, progress: bool = True):
    """The trained expert (eval mode) and its training history, through the cache.

    The first call trains (minutes); later calls with the same config and code load in
    well under a second.
    """
    import lunarlab.dqn as this_module
    from .artifacts import cached

    def build(cfg: DQNConfig) -> dict:
        return train_dqn(cfg, progress=progress)

    artifact = cached("dqn-expert", config, build, code=[this_module], refresh=refresh)
    net = load_state(make_q_net(config), artifact["state_dict"])
    net.eval()
    return net, artifact["history"]
