import dataclasses

import numpy as np
import pytest

from lunarlab import imitation
from lunarlab.envs import EVAL_SEEDS
from lunarlab.imitation import ImitationConfig
from lunarlab.rollout import heuristic_policy

SMALL = ImitationConfig(demo_episodes=2, updates=150, dagger_iterations=2,
                        dagger_episodes=1, holdout_episodes=1)


def test_config_validation_and_seed_parts():
    with pytest.raises(ValueError, match="lr"):
        ImitationConfig(lr=-1.0)
    with pytest.raises(ValueError, match="demo_episodes"):
        ImitationConfig(demo_episodes=0)
    with pytest.raises(ValueError, match="not a training seed"):
        ImitationConfig(seed_offset=EVAL_SEEDS[0])
    with pytest.raises(ValueError, match="unknown seed part"):
        SMALL.seeds("test")
    parts = [SMALL.seeds(p) for p in ("holdout", "demo", "dagger")]
    flat = [s for p in parts for s in p]
    assert len(flat) == len(set(flat)) == SMALL.seeds_needed


def test_demonstrations_refuse_evaluation_seeds():
    with pytest.raises(ValueError, match="not a training seed"):
        imitation.demonstrations(heuristic_policy, [EVAL_SEEDS[0]])


def test_demonstrations_are_the_experts_episodes():
    demos = imitation.demonstrations(heuristic_policy, [0, 1])
    assert demos.observations.shape == (len(demos), 8) and demos.scores.shape == (len(demos), 4)
    assert np.array_equal(demos.actions, demos.scores.argmax(axis=1))
    assert len(demos.returns) == 2
    both = demos + demos
    assert len(both) == 2 * len(demos)


def test_behavioral_cloning_learns_the_expert():
    artifact = imitation.behavioral_cloning(heuristic_policy, dataclasses.replace(SMALL, updates=400))
    h = artifact["history"]
    assert h["loss"][-1] < h["loss"][0]
    assert h["accuracy"] > 0.6  # far above the 25% of guessing


def test_dagger_history_has_one_entry_per_round():
    artifact = imitation.dagger(heuristic_policy, SMALL)
    h = artifact["history"]
    assert len(h["loss"]) == len(h["accuracy"]) == len(h["states"]) == 3
    assert len(h["disagreement"]) == len(h["rollout_return"]) == 2
    assert h["states"][0] < h["states"][1] < h["states"][2]
    assert h["labelled_episodes"] == 4
    assert len(h["validation"]) == len(h["median_gap"]) == 3
    assert h["cpu_seconds"] > 0
    student = imitation.load_student(artifact, SMALL)
    assert student(__import__("torch").zeros(1, 8)).shape == (1, 4)


def test_train_student_is_cached_and_checks_its_method(tmp_path, monkeypatch):
    monkeypatch.setenv("LUNARLAB_CACHE", str(tmp_path))
    from lunarlab.nets import PolicyNet

    expert = PolicyNet()
    a, _ = imitation.train_student("BC", expert, SMALL)
    b, _ = imitation.train_student("BC", expert, SMALL)
    assert len(list(tmp_path.glob("student-bc-*.pt"))) == 1
    for p, q in zip(a.parameters(), b.parameters()):
        assert np.array_equal(p.detach().numpy(), q.detach().numpy())
    with pytest.raises(ValueError, match="unknown imitation method"):
        imitation.train_student("GAIL", expert, SMALL)


def test_time_profile_shapes():
    p = imitation.time_profile(heuristic_policy, heuristic_policy, [0, 1])
    assert np.all(p["disagreement"] == 0)           # the expert agrees with itself
    assert p["landed"].shape == p["crashed"].shape == (1000,)
    assert p["landed"][-1] + p["crashed"][-1] <= 1


def test_score_gap_is_best_minus_second_best():
    scores = np.array([[1.0, 3.0, 2.0, 0.0],    # gap 1
                       [5.0, 5.0, 0.0, 0.0],    # a tie: gap 0
                       [0.0, 0.0, 0.0, 3.0]])   # gap 3
    assert np.allclose(imitation.score_gap(scores), [1.0, 0.0, 3.0])


def test_random_actions_replace_about_the_given_share():
    obs = np.zeros((4000, 8), dtype=np.float32)
    always_main = lambda o: np.tile([0.0, 0.0, 1.0, 0.0], (len(o), 1))
    assert imitation.with_random_actions(always_main, 0.0, np.random.default_rng(0)) is always_main
    noisy = imitation.with_random_actions(always_main, 0.2, np.random.default_rng(0))
    actions = noisy(obs).argmax(axis=1)
    # a random action is the agent's own a quarter of the time: 0.2 * 3/4 = 15% differ
    assert abs((actions != 2).mean() - 0.15) < 0.02
    assert set(np.unique(actions)) == {0, 1, 2, 3}
    with pytest.raises(ValueError, match="rollout_noise"):
        ImitationConfig(rollout_noise=1.0)


def test_accuracy_by_gap_bins_the_states_in_equal_quarters():
    demos = imitation.demonstrations(heuristic_policy, [0])
    rng = np.random.default_rng(0)
    scores = rng.normal(size=demos.scores.shape).astype(np.float32)
    data = imitation.label(lambda o: scores[:len(o)], demos.observations)
    # the expert itself matches everywhere; a constant agent only where its action is the label
    edges, acc = imitation.accuracy_by_gap(lambda o: scores[:len(o)], data)
    assert len(edges) == 5 and np.all(np.diff(edges) >= 0) and np.allclose(acc, 1.0)
    _, acc0 = imitation.accuracy_by_gap(lambda o: np.tile([1.0, 0, 0, 0], (len(o), 1)), data)
    gap = imitation.score_gap(data.scores)
    top = gap >= edges[3]
    assert np.isclose(acc0[-1], (data.actions[top] == 0).mean())
    assert np.isclose(acc0.mean(), (data.actions == 0).mean(), atol=0.01)   # equal quarters
