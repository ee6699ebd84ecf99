"""Making LunarLander environments: seeds, perturbations, reward parts.

Seeds are split four ways, the ranges disjoint, and the split is the same
everywhere in the course:

* training seeds (``0 <= seed < 100_000``) for everything an agent learns from:
  exploration, demonstrations, DAgger rollouts;
* validation seeds (``VALIDATION_SEEDS``) for choosing between checkpoints
  inside a training run;
* development seeds (``DEV_SEEDS``) for everything a person chooses by looking
  at results: recipes, ablations, tuning, benchmarks;
* evaluation seeds (``EVAL_SEEDS``), held out: only the reports the chapters
  print. :func:`check_training_seed` refuses them (and the validation and
  development seeds), and inside :func:`eval_seeds_locked` no episode may run
  on them at all: benchmarks and tuning scripts run under that lock.

``ROBUSTNESS_SUITE`` fixes the perturbed conditions every agent is tested under.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from typing import Any, Iterable, Mapping

import gymnasium as gym
import numpy as np

ENV_ID = "LunarLander-v3"
N_ACTIONS = 4
OBS_DIM = 8
ACTION_NAMES = ("noop", "left engine", "main engine", "right engine")
# The legs in the observation's order: Gymnasium builds legs[0] on the +x side (the right, as the
# lander is drawn) and legs[1] on the -x side.
OBS_NAMES = ("x", "y", "vx", "vy", "angle", "angular velocity", "right leg", "left leg")
MAX_STEPS = 1000
SOLVED_RETURN = 200.0

TRAIN_SEED_LIMIT = 100_000
EVAL_SEEDS = tuple(range(1_000_000, 1_000_100))
VALIDATION_SEEDS = tuple(range(2_000_000, 2_000_030))
DEV_SEEDS = tuple(range(3_000_000, 3_001_000))
_EVAL_SEED_SET = frozenset(EVAL_SEEDS)


def check_training_seed(seed: int) -> int:
    """Return ``seed`` if it may be used for training, else raise ValueError."""
    seed = int(seed)
    if not 0 <= seed < TRAIN_SEED_LIMIT:
        raise ValueError(
            f"seed {seed} is not a training seed: training seeds lie in "
            f"[0, {TRAIN_SEED_LIMIT}); evaluation seeds {EVAL_SEEDS[0]}..{EVAL_SEEDS[-1]} "
            f"validation seeds {VALIDATION_SEEDS[0]}..{VALIDATION_SEEDS[-1]} and development seeds "
            f"{DEV_SEEDS[0]}..{DEV_SEEDS[-1]} are kept apart"
        )
    return seed


def training_seeds(n: int, start: int = 0) -> list[int]:
    """``n`` consecutive training seeds from ``start``."""
    return [check_training_seed(s) for s in range(start, start + n)]


def dev_seeds(n: int, start: int = 0) -> list[int]:
    """``n`` development seeds, from the ``start``-th one (for tuning and benchmarks)."""
    if not (isinstance(n, int) and n >= 1 and isinstance(start, int) and start >= 0
            and start + n <= len(DEV_SEEDS)):
        raise ValueError(f"dev_seeds(n={n!r}, start={start!r}): there are {len(DEV_SEEDS)} development "
                         f"seeds; need n >= 1, start >= 0 and start + n <= {len(DEV_SEEDS)}")
    return list(DEV_SEEDS[start:start + n])


class HeldOutSeedError(RuntimeError):
    """An evaluation seed was used where the held-out seeds are locked away."""


_eval_lock_depth = 0


@contextlib.contextmanager
def eval_seeds_locked():
    """Inside this block, running an episode on an evaluation seed raises
    :class:`HeldOutSeedError`. Tuning scripts and benchmarks run under it, so a
    choice made from their figures cannot have seen the held-out seeds."""
    global _eval_lock_depth
    _eval_lock_depth += 1
    try:
        yield
    finally:
        _eval_lock_depth -= 1


def check_seeds_allowed(seeds: Iterable[int]) -> None:
    """Raise :class:`HeldOutSeedError` if the evaluation seeds are locked and ``seeds`` uses one."""
    if _eval_lock_depth:
        used = sorted(set(int(s) for s in seeds) & _EVAL_SEED_SET)
        if used:
            raise HeldOutSeedError(
                f"evaluation seeds {used[:5]}{'...' if len(used) > 5 else ''} used inside eval_seeds_locked(): "
                f"tuning and benchmarks run on DEV_SEEDS ({DEV_SEEDS[0]}..{DEV_SEEDS[-1]}); "
                f"the held-out seeds are only for the chapters' reports")


@dataclasses.dataclass(frozen=True)
class Perturbation:
    """Changed physical conditions, for robustness tests.

    gravity: in (-12, 0), Gymnasium's allowed range (the default world is -10).
    wind_power: 0 to 20; turbulence_power: 0 to 2. Wind is on when either is > 0.
    push: the size of an extra random shove applied to the lander at reset,
    in the units of the environment's own initial random force (0 to 3).
    """

    gravity: float = -10.0
    wind_power: float = 0.0
    turbulence_power: float = 0.0
    push: float = 0.0

    def __post_init__(self):
        checks = {
            "gravity": (-12.0 < self.gravity < 0.0, "in (-12, 0)"),
            "wind_power": (0.0 <= self.wind_power <= 20.0, "in [0, 20]"),
            "turbulence_power": (0.0 <= self.turbulence_power <= 2.0, "in [0, 2]"),
            "push": (0.0 <= self.push <= 3.0, "in [0, 3]"),
        }
        for name, (ok, allowed) in checks.items():
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or not ok:
                raise ValueError(f"perturbation {name}={value!r} is out of range: allowed {allowed}")

    @classmethod
    def from_any(cls, value: "Perturbation | Mapping[str, Any] | None") -> "Perturbation":
        """Accept a Perturbation, a dict of its fields, or None (no perturbation)."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, Mapping):
            allowed = [f.name for f in dataclasses.fields(cls)]
            unknown = sorted(set(value) - set(allowed))
            if unknown:
                raise ValueError(f"unknown perturbation {unknown}: allowed are {allowed}")
            return cls(**value)
        raise TypeError(f"a perturbation is a Perturbation, a dict or None, not {type(value).__name__}")

    @property
    def is_default(self) -> bool:
        return self == Perturbation()


class InitialPush(gym.Wrapper):
    """Shove the lander once at reset, with a random force drawn from the env's own RNG."""

    def __init__(self, env: gym.Env, push: float):
        super().__init__(env)
        self.push = push

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        if self.push > 0:
            from gymnasium.envs.box2d.lunar_lander import INITIAL_RANDOM

            base = self.env.unwrapped
            fx, fy = base.np_random.uniform(-INITIAL_RANDOM, INITIAL_RANDOM, size=2) * self.push
            base.lander.ApplyForceToCenter((float(fx), float(fy)), True)
        return obs, info


def make_env(perturbation: "Perturbation | Mapping[str, Any] | None" = None,
             render_mode: str | None = None) -> gym.Env:
    """A LunarLander-v3 environment (discrete actions), optionally perturbed.

    Seed it through ``env.reset(seed=...)``; :func:`lunarlab.rollout.run_episode`
    does that for you.
    """
    p = Perturbation.from_any(perturbation)
    env = gym.make(
        ENV_ID,
        render_mode=render_mode,
        gravity=p.gravity,
        enable_wind=p.wind_power > 0 or p.turbulence_power > 0,
        wind_power=p.wind_power,
        turbulence_power=p.turbulence_power,
    )
    if p.push > 0:
        env = InitialPush(env, p.push)
    return env


# The perturbed conditions every agent is tested under (chapters 6-8). Wind is
# on with turbulence; push is in units of the environment's own initial shove.
ROBUSTNESS_SUITE: dict[str, Perturbation] = {
    "wind 10, turbulence 1": Perturbation(wind_power=10.0, turbulence_power=1.0),
    "wind 15, turbulence 1.5": Perturbation(wind_power=15.0, turbulence_power=1.5),
    "gravity -11.5": Perturbation(gravity=-11.5),
    "gravity -7": Perturbation(gravity=-7.0),
    "push 2": Perturbation(push=2.0),
    "push 3": Perturbation(push=3.0),
}


# ---------------------------------------------------------------- reward parts

REWARD_PARTS = ("distance", "speed", "tilt", "leg contact", "main engine", "side engines", "terminal")


def _shaping_terms(obs: np.ndarray) -> np.ndarray:
    """The four shaping potentials of LunarLander, per observation row."""
    obs = np.asarray(obs, dtype=np.float64)
    return np.stack([
        -100 * np.hypot(obs[:, 0], obs[:, 1]),
        -100 * np.hypot(obs[:, 2], obs[:, 3]),
        -100 * np.abs(obs[:, 4]),
        10 * obs[:, 6] + 10 * obs[:, 7],
    ], axis=1)


def reward_parts(observations: np.ndarray, actions: np.ndarray, rewards: np.ndarray,
                 terminated: bool) -> dict[str, np.ndarray]:
    """Split an episode's rewards into LunarLander's parts, step by step.

    ``observations`` has one more row than ``actions`` (it includes the final
    observation). Every non-final step's reward is the change in shaping
    potential (distance to the pad, speed, tilt, legs on the ground) minus
    fuel (0.3 for the main engine, 0.03 for a side engine); a terminal step's
    reward is +100 (came to rest) or -100 (crashed or flew off), replacing the
    rest. The parts are recomputed from the observations, so their sum matches
    the environment's reward up to float32 rounding.
    """
    observations, actions = np.asarray(observations), np.asarray(actions)
    rewards = np.asarray(rewards, dtype=np.float64)
    n = len(actions)
    if observations.shape != (n + 1, OBS_DIM) or rewards.shape != (n,):
        raise ValueError(
            f"need observations of shape ({n + 1}, {OBS_DIM}) and rewards of shape ({n},) "
            f"for {n} actions; got {observations.shape} and {rewards.shape}"
        )
    deltas = np.diff(_shaping_terms(observations), axis=0)
    parts = {name: deltas[:, i] for i, name in enumerate(REWARD_PARTS[:4])}
    parts["main engine"] = -0.30 * (actions == 2)
    parts["side engines"] = -0.03 * np.isin(actions, (1, 3))
    parts["terminal"] = np.zeros(n)
    if terminated and n:
        for name in REWARD_PARTS[:6]:
            parts[name] = parts[name].astype(np.float64)
            parts[name][-1] = 0.0
        parts["terminal"][-1] = rewards[-1]
    return parts
