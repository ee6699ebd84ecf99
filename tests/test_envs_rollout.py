import numpy as np
import pytest
import torch

from lunarlab import envs
from lunarlab.envs import EVAL_SEEDS, VALIDATION_SEEDS, Perturbation, make_env, reward_parts
from lunarlab.evaluate import evaluate
from lunarlab.nets import PolicyNet
from lunarlab.rollout import heuristic_policy, random_policy, run_episode, run_episodes, scores_of


def test_seed_sets_are_disjoint_and_guarded():
    assert not set(EVAL_SEEDS) & set(VALIDATION_SEEDS)
    assert len(EVAL_SEEDS) == 100
    for s in (EVAL_SEEDS[0], VALIDATION_SEEDS[0], -1):
        with pytest.raises(ValueError, match="not a training seed"):
            envs.check_training_seed(s)
    assert envs.training_seeds(3, start=5) == [5, 6, 7]


def test_unknown_perturbation_names_the_allowed_ones():
    with pytest.raises(ValueError, match=r"unknown perturbation \['gravty'\].*gravity"):
        make_env({"gravty": -5})


@pytest.mark.parametrize("field,value", [("gravity", -13), ("gravity", 0.0), ("wind_power", 25),
                                         ("turbulence_power", -1), ("push", 4), ("gravity", float("nan"))])
def test_out_of_range_perturbation(field, value):
    with pytest.raises(ValueError, match=field):
        Perturbation(**{field: value})


def test_perturbations_change_the_physics():
    base = run_episode(heuristic_policy, 3)
    for p in ({"gravity": -4.0}, {"wind_power": 15.0, "turbulence_power": 1.5}, {"push": 2.0}):
        other = run_episode(heuristic_policy, 3, perturbation=p)
        n = min(len(base), len(other))
        assert not np.allclose(base.observations[:n], other.observations[:n]), p


def test_reward_parts_add_up_to_the_rewards():
    for policy in (heuristic_policy, random_policy(1)):
        ep = run_episode(policy, 11)
        parts = reward_parts(ep.observations, ep.actions, ep.rewards, ep.terminated)
        assert set(parts) == set(envs.REWARD_PARTS)
        np.testing.assert_allclose(sum(parts.values()), ep.rewards, atol=1e-3)
        assert parts["terminal"][-1] in (100.0, -100.0)


def test_reward_parts_rejects_misaligned_arrays():
    ep = run_episode(heuristic_policy, 2)
    with pytest.raises(ValueError, match="shape"):
        reward_parts(ep.observations[:-1], ep.actions, ep.rewards, ep.terminated)


def test_same_seeds_same_numbers():
    net = PolicyNet()
    a = run_episodes(net, [1, 2, 3])
    b = run_episodes(net, [3, 1, 2])
    by_seed = {e.seed: e for e in b}
    for e in a:
        np.testing.assert_array_equal(e.observations, by_seed[e.seed].observations)
        assert e.ret == by_seed[e.seed].ret


def test_lockstep_matches_single_episodes():
    batch = run_episodes(heuristic_policy, [4, 5])
    for e in batch:
        single = run_episode(heuristic_policy, e.seed)
        np.testing.assert_array_equal(single.actions, e.actions)


def test_episode_records_and_outcomes():
    ep = run_episode(heuristic_policy, 0)
    assert ep.observations.shape == (len(ep) + 1, 8)
    assert ep.outcome in ("landed", "crashed", "hovered")
    hover = run_episode(lambda obs: np.tile([1.0, 0, 0, 0], (len(obs), 1)), 0, max_steps=30)
    assert len(hover) == 30 and hover.truncated and hover.outcome == "hovered"


def test_wrong_policy_output_is_named():
    with pytest.raises(ValueError, match=r"shape \(1, 3\).*expected \(1, 4\)"):
        run_episode(lambda obs: np.zeros((len(obs), 3)), 0)
    with pytest.raises(ValueError, match="observations must have shape"):
        scores_of(PolicyNet(), np.zeros((2, 7)))
    with pytest.raises(TypeError, match="torch module or a function"):
        run_episode("not a policy", 0)


def test_epsilon_needs_an_rng_and_a_valid_value():
    with pytest.raises(ValueError, match="rng"):
        run_episodes(heuristic_policy, [0], epsilon=0.1)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        run_episodes(heuristic_policy, [0], epsilon=1.5, rng=np.random.default_rng(0))


def test_evaluation_protocol():
    with pytest.raises(ValueError, match="at least one episode"):
        evaluate(heuristic_policy, seeds=[])
    result = evaluate(heuristic_policy, "heuristic", seeds=EVAL_SEEDS[:10])
    assert result.n == 10 and result.seeds == tuple(EVAL_SEEDS[:10])
    assert result.landed + result.crashed + result.hovered == 10
    row = result.row()
    assert row["agent"] == "heuristic" and row["mean"] == pytest.approx(result.mean, abs=0.01)
    assert np.isclose(result.std, np.std(result.returns))


def test_policy_net_shape_and_errors():
    net = PolicyNet()
    assert net(torch.zeros(5, 8)).shape == (5, 4)
    assert [m.out_features for m in net.body if isinstance(m, torch.nn.Linear)] == [128, 128, 4]
    with pytest.raises(ValueError, match="positive"):
        PolicyNet(hidden=(128, 0))


def test_run_episodes_takes_one_perturbation_per_seed():
    from lunarlab.envs import DEV_SEEDS

    seeds = DEV_SEEDS[:2]
    windy, heavy = Perturbation(wind_power=15.0, turbulence_power=1.5), Perturbation(gravity=-11.5)
    mixed = run_episodes(heuristic_policy, seeds, [windy, heavy])
    alone = [run_episodes(heuristic_policy, [s], p)[0] for s, p in zip(seeds, [windy, heavy])]
    for a, b in zip(mixed, alone):
        assert np.array_equal(a.observations, b.observations) and np.array_equal(a.rewards, b.rewards)
    assert not np.array_equal(mixed[0].observations[:50], run_episodes(heuristic_policy, seeds[:1])[0].observations[:50])
    with pytest.raises(ValueError, match="one perturbation per seed"):
        run_episodes(heuristic_policy, seeds, [windy])
