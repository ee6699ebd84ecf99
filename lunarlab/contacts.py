"""What the leg-contact flags say, against what the physics holds.

The last two numbers of a LunarLander observation say whether each leg
touches the ground. Gymnasium keeps them with a contact listener: a leg's flag
is set when any of its contacts with the ground begins and cleared when any
ends. The ground is a chain of straight pieces, so a foot standing where two
pieces meet touches both; when it lets go of one, the flag reads 0 while the
foot still stands on the other.

:func:`replay_contacts` flies a recorded episode again, from its seed and
with its actions, and reads each step's truth from Box2D: whether each leg
touches the ground and how many pieces of ground it touches. It checks that
the replay is the recorded flight, observation for observation.

Nothing here is imported by the training code, so no trained model's cache
key depends on it.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .envs import OBS_NAMES, Perturbation, make_env
from .rollout import Episode

LEGS = tuple(name.removesuffix(" leg") for name in OBS_NAMES[6:8])   # ("right", "left")


def pieces_touched(env) -> tuple[int, int]:
    """Per leg, how many pieces of ground it touches now (0: in the air)."""
    legs = env.unwrapped.legs
    return tuple(sum(edge.contact.touching for edge in leg.contacts) for leg in legs)


def replay_contacts(episode: Episode, perturbation: Perturbation | None = None) -> pd.DataFrame:
    """One row per step and leg after each action of ``episode``: the observation's
    flag, the number of ground pieces the leg touches, and whether the flag
    disagrees with the physics ("wrong"). ``perturbation`` must be the condition
    the episode was flown under; a replay that departs from the record raises."""
    env = make_env(perturbation)
    try:
        obs, _ = env.reset(seed=int(episode.seed))
        if not np.array_equal(obs, episode.observations[0]):
            raise ValueError(f"seed {episode.seed} does not start where the episode does: "
                             "is it the episode's seed and condition?")
        rows = []
        for t, action in enumerate(episode.actions):
            obs, *_ = env.step(int(action))
            if not np.array_equal(obs, episode.observations[t + 1]):
                raise ValueError(f"the replay of seed {episode.seed} departs from the episode at step {t + 1}: "
                                 "was it flown under another condition, or with other actions?")
            for leg, (flag, pieces) in enumerate(zip(obs[6:8], pieces_touched(env))):
                rows.append({"step": t + 1, "leg": LEGS[leg], "flag": bool(flag), "pieces": int(pieces),
                             "wrong": bool(flag) != (pieces > 0)})
    finally:
        env.close()
    return pd.DataFrame(rows)
