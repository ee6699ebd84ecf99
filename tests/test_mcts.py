import dataclasses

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


def test_fast_scores_of_a_row_do_not_depend_on_the_rest_of_the_batch():
    torch.manual_seed(0)
    net = PolicyNet((256, 256)).eval()        # wide layers: one matrix product over the batch differed here
    obs = np.random.default_rng(1).normal(size=(400, 8)).astype(np.float32)
    scores = fast_scores(net)
    whole = scores(obs)
    for n in (1, 3, 16, 137, 399):
        assert np.array_equal(np.concatenate([scores(obs[i:i + n]) for i in range(0, 400, n)]), whole), n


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
                dict(leaf_value="critic"), dict(gamma=0.0), dict(root_noise=1.0), dict(fly_prior=1.5),
                dict(fly_prior=-0.1), dict(repeat=0), dict(override_margin=-1.0)):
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
    with pytest.raises(ValueError, match="trained_temperature"):
        SelfPlayConfig(trained_temperature=0.0)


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


# ------------------------------------------------------------ the value head, parallel planning, the course's agents

def test_returns_to_go_discount_from_the_end():
    from lunarlab.mcts import returns_to_go

    assert np.allclose(returns_to_go([1.0, 2.0, 4.0], 0.5), [1 + 0.5 * (2 + 0.5 * 4), 2 + 0.5 * 4, 4.0])
    assert np.allclose(returns_to_go([1.0, 1.0], 1.0), [2.0, 1.0])
    assert len(returns_to_go([], 0.9)) == 0


def test_fit_value_learns_returns_repeatably_and_warm_starts():
    from lunarlab.mcts import fit_value

    rng = np.random.default_rng(0)
    obs = rng.normal(size=(512, 8)).astype(np.float32)
    target = 150.0 * obs[:, 1] - 40.0               # in return units, far from the net's unit scale
    a, b = fit_value(obs, target, steps=600), fit_value(obs, target, steps=600)
    with torch.no_grad():
        pred = a(torch.as_tensor(obs))[:, 0].numpy()
        assert np.array_equal(pred, b(torch.as_tensor(obs))[:, 0].numpy())
    assert 1 - np.mean((pred - target) ** 2) / np.var(target) > 0.9
    warm = fit_value(obs, target, steps=1, lr=1e-12, start=a)      # a warm start begins where it was
    with torch.no_grad():
        assert np.allclose(warm(torch.as_tensor(obs))[:, 0].numpy(), pred, atol=1e-2)
    with pytest.raises(ValueError, match="as many targets"):
        fit_value(obs, target[:3])


def test_without_search_in_contact_the_prior_flies_while_a_leg_touches():
    net = small_net(2)
    config = MCTSConfig(simulations=4, rollout_steps=3, search_in_contact=False)
    out = plan_episodes(net, [5, 6], config, max_steps=400)
    touching = np.concatenate([e.observations[:-1, 6:8].max(axis=1) > 0.5 for e in out.episodes])
    visits = np.concatenate(out.visits)
    actions = np.concatenate([e.actions for e in out.episodes])
    greedy = scores_of(net, np.concatenate([e.observations[:-1] for e in out.episodes])).argmax(axis=1)
    assert touching.any() and (~touching).any()
    assert np.all(visits[touching].sum(axis=1) == 0) and np.all(visits[~touching].sum(axis=1) >= 4)   # + the kept subtree's
    assert np.array_equal(actions[touching], greedy[touching])
    assert out.simulations == 4 * int((~touching).sum())
    with pytest.raises(ValueError, match="no visit target"):
        visit_targets(visits)


def test_with_fly_prior_the_network_flies_and_search_only_labels():
    net = small_net(3)
    config = MCTSConfig(simulations=6, rollout_steps=3)
    searched = plan_episodes(net, [7, 8], config, max_steps=120)
    flown = plan_episodes(net, [7, 8], dataclasses.replace(config, fly_prior=1.0), max_steps=120)
    half = plan_episodes(net, [7, 8], dataclasses.replace(config, fly_prior=0.5), max_steps=120)
    for out in (searched, flown, half):
        assert all(v.sum(axis=1).min() >= 6 for v in out.visits)        # every step searched and labelled
    obs = [e.observations[:-1] for e in flown.episodes]
    assert all(np.array_equal(e.actions, scores_of(net, o).argmax(axis=1)) for e, o in zip(flown.episodes, obs))
    most_visited = lambda out: np.array([np.lexsort((p, v))[-1] for v, p in   # ties: the higher prior
                                         zip(np.concatenate(out.visits), np.concatenate(out.priors))])
    taken = lambda out: np.concatenate([e.actions for e in out.episodes])
    assert np.array_equal(taken(searched), most_visited(searched))     # by default search flies
    assert 0 < np.mean(taken(half) != most_visited(half)) < np.mean(taken(flown) != most_visited(flown))


@pytest.mark.parametrize("margin", [1.0, 1e9])
def test_with_an_override_margin_search_overrides_the_prior_only_on_clear_evidence(margin):
    net = small_net(3)
    config = MCTSConfig(simulations=8, rollout_steps=3, override_margin=margin)
    out = plan_episodes(net, [7, 8], config, max_steps=120)
    free = plan_episodes(net, [7, 8], dataclasses.replace(config, override_margin=0.0), max_steps=120)
    greedy = np.concatenate([scores_of(net, e.observations[:-1]).argmax(axis=1) for e in out.episodes])
    visits, values = np.concatenate(out.visits), np.concatenate(out.values)
    best = np.array([np.lexsort((p, v))[-1] for v, p in zip(visits, np.concatenate(out.priors))])
    rows = np.arange(len(best))
    clear = (best == greedy) | (visits[rows, greedy] == 0) | (values[rows, best] - values[rows, greedy] > margin)
    taken = np.concatenate([e.actions for e in out.episodes])
    assert np.array_equal(taken, np.where(clear, best, greedy))
    assert (~clear).any()                                          # the margin changed some steps
    free_taken = np.concatenate([e.actions for e in free.episodes])
    free_greedy = np.concatenate([scores_of(net, e.observations[:-1]).argmax(axis=1) for e in free.episodes])
    assert np.mean(taken != greedy) < np.mean(free_taken != free_greedy)   # fewer overrides than without


def test_a_held_action_is_one_edge_of_discounted_rewards_and_one_decision_per_hold():
    env = make_env()
    env.reset(seed=3)
    sims = [Simulator(3, rng=0), Simulator(3, rng=0)]
    for sim in sims:
        sim.restore(snapshot(env))
    root = Node(np.array([0.1, 0.6, 0.2, 0.1]))
    path, rewards, obs, _ = select(root, sims[0], MinMax(), 1.0, repeat=3, gamma=0.5)
    steps = [sims[1].step(1) for _ in range(3)]
    assert path == [(root, 1)] and np.array_equal(obs, steps[-1][0])
    assert rewards == [pytest.approx(steps[0][1] + 0.5 * steps[1][1] + 0.25 * steps[2][1])]

    net = small_net(5)
    out = plan_episodes(net, [5, 6], MCTSConfig(simulations=4, rollout_steps=3, repeat=3), max_steps=40)
    decisions = 0
    for e, v in zip(out.episodes, out.visits):
        assert len(e) == 40 and len(v) == 40
        for start in range(0, 40, 3):               # each decision's action and visits, held for 3 steps
            assert len(set(e.actions[start:start + 3])) == 1 and (v[start:start + 3] == v[start]).all()
            decisions += 1
        assert v[0].sum() == 4 and v[3].sum() > 4   # the kept subtree is the one under the held action
    assert out.simulations == 4 * decisions == 4 * out.decisions
    held_once = plan_episodes(net, [5], MCTSConfig(simulations=4, rollout_steps=3, repeat=1), max_steps=40)
    assert held_once.simulations == 4 * 40 == 4 * held_once.decisions


def test_a_step_left_to_the_prior_is_not_held():
    net = small_net(2)
    with torch.no_grad():
        net.body[-1].bias[:] = torch.tensor([20.0, 0.0, 0.0, 0.0])    # a prior that lets the lander fall
    config = MCTSConfig(simulations=4, rollout_steps=3, search_in_contact=False, repeat=3, fly_prior=1.0)
    out = plan_episodes(net, [5, 6], config, max_steps=400)
    visits = np.concatenate(out.visits)
    left_to_prior = int((visits.sum(axis=1) == 0).sum())       # a leg down: one decision per step
    assert left_to_prior > 0
    assert out.simulations == 4 * (out.decisions - left_to_prior)


def test_parallel_planning_gives_the_same_episodes_as_one_process():
    from lunarlab.mcts import plan_parallel

    net, seeds = small_net(4), [11, 12, 13, 14, 15, 16, 17, 18]
    config = MCTSConfig(simulations=3, rollout_steps=2)
    one = plan_episodes(net, seeds, config)
    two = plan_parallel(net, seeds, config, workers=2)
    assert [e.seed for e in two.episodes] == seeds
    for a, b, va, vb in zip(one.episodes, two.episodes, one.visits, two.visits):
        assert np.array_equal(a.actions, b.actions) and np.array_equal(a.rewards, b.rewards)
        assert np.array_equal(va, vb)
    assert one.simulations == two.simulations and one.simulated_steps == two.simulated_steps > 0
    assert one.decisions == two.decisions == sum(len(e) for e in one.episodes)


def test_the_value_leaf_is_used_and_the_course_agents_are_named():
    from lunarlab.mcts import course_agent

    net, seeds = small_net(5), [21, 22]
    config = MCTSConfig(simulations=4, rollout_steps=0, leaf_value="value", gamma=0.99)
    def constant_value(v):
        value = PolicyNet((4,), n_actions=1)
        with torch.no_grad():
            value.body[-1].weight.zero_()
            value.body[-1].bias.fill_(v)
        return value.eval()
    hopeful, gloomy = constant_value(1e4), constant_value(-1e4)   # every leaf superb / every leaf dire
    up = plan_episodes(net, seeds, config, value=hopeful, max_steps=3)
    down = plan_episodes(net, seeds, config, value=gloomy, max_steps=3)
    assert np.nanmax(up.values[0][0]) > 1e3 and np.nanmax(down.values[0][0]) < -1e3
    with pytest.raises(ValueError, match="mcts-dagger"):
        course_agent("mcts", load=None)
