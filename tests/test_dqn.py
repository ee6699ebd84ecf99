"""Tests of the Double DQN expert (lunarlab.dqn) and its exercise check."""

import math

import numpy as np
import pytest
import torch

from lunarlab.dqn import (DQNConfig, double_dqn_target, load_expert, load_state, make_q_net, train_dqn,
                          validation_score)
from lunarlab.nets import PolicyNet

TINY = dict(total_steps=3_000, n_envs=4, learning_starts=1_000, buffer_size=5_000, batch_size=32,
            eval_every=3_000, eval_start=3_000)


# ---------------------------------------------------------------- config validation

@pytest.mark.parametrize("field, value, words", [
    ("lr", -1e-3, "learning rate"),
    ("lr", 0.0, "learning rate"),
    ("gamma", 1.0, "[0, 1)"),
    ("gamma", -0.1, "[0, 1)"),
    ("buffer_size", 64, "at least batch_size="),
    ("lr_schedule", "exponential", "allowed are"),
    ("loss", "l1", "allowed are"),
    ("select_by", "best", "allowed are"),
    ("n_envs", 0, ">= 1"),
    ("n_step", 1.5, "integer"),
    ("tau", 0.0, "(0, 1]"),
    ("eps_end", 2.0, "eps_end"),
    ("hidden", (), "layer widths"),
    ("learning_starts", 10**9, "total_steps"),
])
def test_config_rejects_bad_values(field, value, words):
    with pytest.raises(ValueError) as err:
        DQNConfig(**{field: value})
    assert field in str(err.value) and words in str(err.value)


def test_config_rejects_held_out_seed():
    with pytest.raises(ValueError, match="not a training seed"):
        DQNConfig(seed=1_000_000)


def test_config_schedules():
    cfg = DQNConfig(total_steps=1000, learning_starts=0, eps_fraction=0.5, lr=1e-3, lr_final=1e-4)
    assert cfg.epsilon(0) == 1.0 and cfg.epsilon(500) == pytest.approx(cfg.eps_end)
    assert cfg.epsilon(250) == pytest.approx((1.0 + cfg.eps_end) / 2)
    assert cfg.learning_rate(0) == pytest.approx(1e-3) and cfg.learning_rate(1000) == pytest.approx(1e-4)
    cos = DQNConfig(total_steps=1000, learning_starts=0, lr_schedule="cosine", lr=1e-3, lr_final=1e-4)
    assert cos.learning_rate(500) == pytest.approx(5.5e-4)


# ---------------------------------------------------------------- the target

def test_double_dqn_target_hand_computed():
    rewards = torch.tensor([1.0, 2.0, -100.0])
    q_online = torch.tensor([[0.0, 5.0], [3.0, 1.0], [9.0, 0.0]])   # picks 1, 0, 0
    q_target = torch.tensor([[7.0, 4.0], [2.0, 6.0], [8.0, 8.0]])   # scores 4, 2, (terminal)
    dones = torch.tensor([0.0, 0.0, 1.0])
    y = double_dqn_target(rewards, q_online, q_target, dones, 0.5)
    assert torch.allclose(y, torch.tensor([1.0 + 0.5 * 4.0, 2.0 + 0.5 * 2.0, -100.0]))
    # per-sample discounts (n-step returns) and numpy inputs give the same numbers
    g = torch.tensor([0.5, 0.25, 0.9])
    y2 = double_dqn_target(rewards, q_online, q_target, dones, g)
    assert torch.allclose(y2, torch.tensor([3.0, 2.5, -100.0]))
    y3 = double_dqn_target(rewards.numpy(), q_online.numpy(), q_target.numpy(), dones.numpy(), 0.5)
    assert np.allclose(y3, y.numpy())


# ---------------------------------------------------------------- training

@pytest.fixture(scope="module")
def tiny_artifact():
    return train_dqn(DQNConfig(**TINY), progress=False)


def test_tiny_training_history(tiny_artifact):
    h = tiny_artifact["history"]
    for key in ("episode_returns", "episode_end_steps", "losses", "loss_steps", "epsilon",
                "epsilon_steps", "val_steps", "val_mean", "val_std", "val_score", "cpu_seconds",
                "env_steps", "grad_steps", "best_step"):
        assert key in h, key
    assert h["env_steps"] == 3_000
    assert h["grad_steps"] == len(range(1_000, 3_001, 4))   # one update per 4 env steps
    assert len(h["episode_returns"]) == len(h["episode_end_steps"]) > 0
    assert len(h["val_mean"]) == 1 and all(math.isfinite(x) for x in h["losses"])
    assert tiny_artifact["config"]["total_steps"] == 3_000


def test_tiny_training_is_repeatable(tiny_artifact):
    again = train_dqn(DQNConfig(**TINY), progress=False)
    assert again["history"]["episode_returns"] == tiny_artifact["history"]["episode_returns"]
    for k, v in tiny_artifact["state_dict"].items():
        assert torch.equal(v, again["state_dict"][k])


def test_early_stopping_is_the_first_part_of_the_full_run():
    """With ``patience`` the run stops after that many validations without a new best, and
    what it trained is the full run's first part: the same validations, the same kept checkpoint."""
    cfg = dict(TINY, total_steps=6_000, eval_every=1_000, eval_start=1_000)
    full = train_dqn(DQNConfig(**cfg, patience=None), progress=False)
    scores = full["history"]["val_score"]
    assert len(scores) == 6 and not full["history"]["stopped_early"]
    # where patience=1 must stop: at the first validation that does not beat the best before it
    best, stop = -math.inf, None
    for i, s in enumerate(scores):
        if s > best:
            best = s
        elif stop is None:
            stop = i
    assert stop is not None, f"every validation improved ({scores}): pick a run that stalls"
    early = train_dqn(DQNConfig(**cfg, patience=1), progress=False)
    h = early["history"]
    assert h["stopped_early"] and h["env_steps"] == full["history"]["val_steps"][stop] < 6_000
    assert h["val_score"] == scores[:stop + 1]
    for key in ("episode_returns", "losses"):     # the same training, step for step, up to the stop
        assert h[key] == full["history"][key][:len(h[key])] and h[key]
    # the kept checkpoint is the best of the validations it ran, and flies that score again
    assert h["best_step"] == h["val_steps"][int(np.argmax(scores[:stop + 1]))]
    assert validation_score(load_state(make_q_net(DQNConfig(**cfg)), early["state_dict"]))[0] == h["best_score"]


def test_patience_needs_a_score_to_wait_for():
    with pytest.raises(ValueError, match="patience"):
        DQNConfig(select_by="last", patience=4)
    with pytest.raises(ValueError, match="patience"):
        DQNConfig(patience=0)
    DQNConfig(select_by="last", patience=None)


def test_artifact_round_trips_weights_only(tiny_artifact, tmp_path):
    path = tmp_path / "a.pt"
    torch.save(tiny_artifact, path)
    loaded = torch.load(path, weights_only=True)
    net = load_state(PolicyNet((128, 128)), loaded["state_dict"])
    assert net(torch.zeros(5, 8)).shape == (5, 4)


def test_wrong_architecture_gives_clear_error(tiny_artifact):
    with pytest.raises(ValueError, match="expected parameter shapes"):
        load_state(PolicyNet((64, 64)), tiny_artifact["state_dict"])
    with pytest.raises(ValueError, match="do not fit"):
        load_state(make_q_net(DQNConfig(dueling=True)), tiny_artifact["state_dict"])


def test_load_expert_through_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LUNARLAB_CACHE", str(tmp_path))
    cfg = DQNConfig(**TINY, dueling=True)
    net, history = load_expert(cfg, progress=False)
    assert not net.training and history["env_steps"] == 3_000
    assert len(list(tmp_path.glob("dqn-expert-*.pt"))) == 1
    net2, history2 = load_expert(cfg, progress=False)   # second call: from disk
    assert history2["cpu_seconds"] == history["cpu_seconds"]
    obs = torch.randn(3, 8)
    assert torch.equal(net(obs), net2(obs))
