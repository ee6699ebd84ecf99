import numpy as np
import pytest
import torch

from lunarlab.envs import make_env
from lunarlab.mcts import (MCTSConfig, MinMax, Node, backup, fast_scores, plan_episodes, plan_step,
                           puct_scores, select, softened_priors, visit_targets)
from lunarlab.nets import PolicyNet
from lunarlab.rollout import scores_of
from lunarlab.simulator import Simulator, snapshot


def small_net(seed=0):
    torch.manual_seed(seed)
    return PolicyNet((16, 16)).eval()


def test_softened_priors_are_distributions_and_flatter_with_temperature():
    logits = np.array([[8.0, 0.0, 0.0, 0.0], [1.0, 2.0, 3.0, 4.0]])
    sharp, soft = softened_priors(logits, 1.0), softened_priors(logits, 4.0)
    assert np.allclose(sharp.sum(axis=1), 1) and np.allclose(soft.sum(axis=1), 1)
    assert sharp[0, 0] > 0.99 and soft[0, 0] < 0.9
    assert np.all(np.diff(soft[1]) > 0)


def test_fast_scores_match_the_network():
    net = small_net()
    obs = np.random.default_rng(0).normal(size=(7, 8)).astype(np.float32)
    assert np.allclose(fast_scores(net)(obs), scores_of(net, obs), atol=1e-5)
    fn = lambda o: np.ones((len(o), 4))
    assert np.array_equal(fast_scores(fn)(obs), np.ones((7, 4)))


def test_backup_adds_rewards_up_the_path_and_puct_prefers_the_prior_when_untried():
    root = Node(np.array([0.1, 0.6, 0.2, 0.1]))
    bounds = MinMax()
    env = make_env()
    env.reset(seed=3)
    sim = Simulator(3)
    sim.restore(snapshot(env))
    path, rewards, obs, ended = select(root, sim, bounds, 1.0)
    assert path == [(root, 1)] and len(rewards) == 1 and obs.shape == (8,) and not ended
    child = Node(np.full(4, 0.25))
    root.children[1] = child
    backup([(root, 1), (child, 3)], [2.0, -1.0], 10.0, bounds, gamma=0.5)
    assert child.N[3] == 1 and child.W[3] == pytest.approx(-1.0 + 0.5 * 10.0)
    assert root.N[1] == 1 and root.W[1] == pytest.approx(2.0 + 0.5 * 4.0)
    scores = puct_scores(root, bounds, 1.0)
    assert scores.shape == (4,) and np.argmax(scores) == 1


def test_config_rejects_bad_values():
    for bad in (dict(simulations=0), dict(prior_temperature=0), dict(rollout_policy="random"),
                dict(leaf_value="critic"), dict(gamma=0.0), dict(root_noise=1.0)):
        with pytest.raises(ValueError):
            MCTSConfig(**bad)
    with pytest.raises(ValueError, match="value network"):
        plan_episodes(small_net(), [1], MCTSConfig(leaf_value="value"))


def test_the_planners_choice_does_not_depend_on_the_real_envs_rng():
    net, config = small_net(), MCTSConfig(simulations=12, rollout_steps=10)
    env = make_env()
    obs, _ = env.reset(seed=11)
    for _ in range(15):
        obs, *_ = env.step(2)
    first = plan_step(net, env, 11, obs, config)
    env.unwrapped.np_random.random(500)             # the real world's future noise changes
    second = plan_step(net, env, 11, obs, config)
    assert np.array_equal(first.N, second.N) and np.allclose(first.W, second.W)
    other = plan_step(net, env, 11, obs, MCTSConfig(simulations=12, rollout_steps=10, seed=1))
    assert not np.allclose(first.W, other.W), "the planner's own seed does change its noise"


def test_lockstep_planning_equals_planning_each_episode_alone():
    net, config = small_net(1), MCTSConfig(simulations=4, rollout_steps=5)
    together = plan_episodes(net, [3, 4], config, max_steps=30)
    alone = [plan_episodes(net, [s], config, max_steps=30) for s in (3, 4)]
    for i, single in enumerate(alone):
        assert np.array_equal(together.episodes[i].actions, single.episodes[0].actions)
        assert np.allclose(together.episodes[i].rewards, single.episodes[0].rewards)
        assert np.array_equal(together.visits[i], single.visits[0])


@pytest.mark.parametrize("reuse", [True, False])
def test_subtree_reuse_keeps_the_visits_under_the_action_taken(reuse):
    net = small_net(2)
    out = plan_episodes(net, [5], MCTSConfig(simulations=8, rollout_steps=5, reuse=reuse), max_steps=6)
    totals = out.visits[0].sum(axis=1)
    assert totals[0] == 8
    if reuse:
        assert (totals[1:] > 8).all()
    else:
        assert (totals == 8).all()
    assert len(out.episodes[0]) == 6 and out.episodes[0].truncated


def test_visit_targets_sharpen_with_a_low_temperature():
    visits = np.array([[6.0, 2.0, 0.0, 2.0]])
    assert np.allclose(visit_targets(visits, 1.0), [[0.6, 0.2, 0.0, 0.2]])
    cold = visit_targets(visits, 0.5)
    assert np.isclose(cold.sum(), 1) and cold[0, 0] > 0.6


def test_self_play_records_every_generation_and_keeps_the_best():
    from lunarlab.mcts import SelfPlayConfig, mcts_self_play

    config = SelfPlayConfig(generations=2, episodes=1, updates=5, batch_size=8, dev_episodes=2,
                            mcts=MCTSConfig(simulations=2, rollout_steps=2))
    out = mcts_self_play(small_net(3), config, progress=False)
    h = out["history"]
    assert len(h["dev_mean"]) == 3 and len(h["loss"]) == 2 and len(h["planned_mean"]) == 2
    assert h["states"][1] > h["states"][0] > 0
    assert h["best_generation"] == int(np.argmax(h["dev_mean"]))
    net = PolicyNet((16, 16))
    net.load_state_dict(out["state_dict"])
    with pytest.raises(ValueError, match="generations"):
        SelfPlayConfig(generations=7)


def stub(*args):
    raise NotImplementedError


def test_puct_exercise_check_rejects_known_wrong_answers():
    from lunarlab import exercises

    right = lambda q, p, n, c: q + c * p * np.sqrt(max(n.sum(), 1.0)) / (1.0 + n)
    assert exercises.check_puct_score(right)
    assert not exercises.check_puct_score(stub)
    wrong = [lambda q, p, n, c: q + c * p * n.sum() / (1.0 + n),                     # no square root
             lambda q, p, n, c: q + c * p * np.sqrt(max(n.sum(), 1.0)) / np.maximum(n, 1),  # no +1
             lambda q, p, n, c: c * p * np.sqrt(max(n.sum(), 1.0)) / (1.0 + n)]        # no Q
    for fn in wrong:
        with pytest.raises(exercises.ExerciseFailed):
            exercises.check_puct_score(fn)


def test_visit_target_exercise_check_rejects_known_wrong_answers():
    from lunarlab import exercises

    assert exercises.check_visit_target(lambda v, t: v ** (1 / t) / (v ** (1 / t)).sum(axis=1, keepdims=True))
    assert not exercises.check_visit_target(stub)
    wrong = [lambda v, t: v / v.sum(axis=1, keepdims=True),                      # ignores the temperature
             lambda v, t: v ** t / (v ** t).sum(axis=1, keepdims=True),             # T instead of 1 / T
             lambda v, t: v ** (1 / t) / (v ** (1 / t)).sum()]                      # normalised over the batch
    for fn in wrong:
        with pytest.raises(exercises.ExerciseFailed):
            exercises.check_visit_target(fn)
