import numpy as np
import pytest

from lunarlab import road


def test_seed_7_reproduces_the_blog():
    result = road.run_experiment(seed=7)
    assert result.summary() == "off the road by t=200: BC 92%, DAgger 0%, expert 0%"


def test_same_seed_same_numbers_and_seed_matters():
    a, b = road.run_experiment(seed=3), road.run_experiment(seed=3)
    np.testing.assert_array_equal(a.deviations["BC"], b.deviations["BC"])
    c = road.run_experiment(seed=4)
    assert not np.array_equal(a.deviations["BC"], c.deviations["BC"])


def test_off_road_is_cumulative_and_exits_are_first_exits():
    world = road.Road()
    dev = np.array([[0.1, 0.6, 0.2, 0.1], [0.1, 0.1, 0.1, 0.1]])
    np.testing.assert_array_equal(world.off_road(dev), [0, 50, 50, 50])
    np.testing.assert_array_equal(world.first_exits(dev), [1, -1])


def test_aggregate_labels_with_the_expert_and_keeps_old_data():
    S0, a0 = np.zeros((2, 2)), np.array([1.0, 2.0])
    S1 = np.array([[0.0, 1.0]])
    S, a = road.aggregate(S0, a0, S1, np.array([9.0]), lambda S: -S[:, 1])
    assert S.shape == (3, 2) and list(a) == [1.0, 2.0, -1.0]


def test_dagger_without_rounds_is_bc():
    result = road.run_experiment(seed=7, config=road.RoadConfig(dagger_rounds=0))
    assert result.dagger_dataset_size == len(result.demo_states)


def test_bad_config():
    with pytest.raises(ValueError, match="horizon"):
        road.RoadConfig(horizon=0)
    with pytest.raises(ValueError, match="test_episodes"):
        road.RoadConfig(test_episodes=0)


def test_per_step_disagreement_and_the_two_bounds():
    world = road.Road()
    # two episodes of three steps; the learner is off by 0.1 wherever y > 0
    states = np.array([[[0.0, 1.0], [0.1, -1.0], [0.2, 1.0]],
                       [[0.0, -1.0], [0.1, -1.0], [0.2, 1.0]]])
    learner = lambda x, y: world.expert(x, y) + (0.1 if y > 0 else 0.0)
    np.testing.assert_allclose(road.disagreement_per_step(world, learner, states, tol=0.05), [0.5, 0, 1])
    assert road.disagreement(world, learner, states.reshape(-1, 2), tol=0.05) == 0.5
    assert road.disagreement_per_step(world, learner, states, tol=0.2).max() == 0
    np.testing.assert_allclose(road.pooled_bound(1.0, 0.5, [3, 10]), [5.5, 51.0])
    np.testing.assert_allclose(road.per_step_bound(1.0, 1.0, [3, 10]), [7.0, 56.0])


def test_noise_matched_demonstrations_keep_bc_on_the_road():
    import dataclasses

    c = road.RoadConfig()
    result = road.run_experiment(7, dataclasses.replace(c, demo_noise=c.test_noise,
                                                        demo_spread=c.test_spread))
    assert result.final_off_road("BC") <= 2, result.summary()


def test_cached_horizon_sweep_is_the_sweep(tmp_path, monkeypatch):
    monkeypatch.setenv("LUNARLAB_CACHE", str(tmp_path))
    config = road.RoadConfig(dagger_rounds=1)
    direct = road.horizon_sweep([20, 40], [1], config)
    for _ in range(2):                     # built, then loaded
        cached = road.load_horizon_sweep([20, 40], [1], config)
        np.testing.assert_array_equal(cached["horizons"], direct["horizons"])
        for k in ("epsilon", "epsilon_max"):
            np.testing.assert_array_equal(cached[k], direct[k])
        for name, c in direct["costs"].items():
            np.testing.assert_array_equal(cached["costs"][name], c)
    assert len(list(tmp_path.glob("road-horizon-sweep-*.pt"))) == 1
