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
