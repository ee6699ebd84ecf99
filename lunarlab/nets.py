"""The policy network shared by every agent: observations in, 4 action scores out."""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from .envs import N_ACTIONS, OBS_DIM


class PolicyNet(nn.Module):
    """A multilayer perceptron, 8 -> 128 -> 128 -> 4 by default (the report's network).

    Its outputs are action scores: Q-values for the DQN expert, logits for the
    imitation students. Either way the greedy action is the argmax.
    """

    def __init__(self, hidden: Sequence[int] = (128, 128), obs_dim: int = OBS_DIM,
                 n_actions: int = N_ACTIONS):
        super().__init__()
        hidden = tuple(int(h) for h in hidden)
        if not hidden or min(hidden) < 1:
            raise ValueError(f"hidden layer sizes must be positive integers, got {hidden}")
        self.hidden = hidden
        sizes = (obs_dim, *hidden)
        layers: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            layers += [nn.Linear(a, b), nn.ReLU()]
        layers.append(nn.Linear(sizes[-1], n_actions))
        self.body = nn.Sequential(*layers)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.body(obs)
