import dataclasses
import io

import numpy as np
import pytest
import torch

from lunarlab import selfplay
from lunarlab.envs import EVAL_SEEDS, ROBUSTNESS_SUITE, Perturbation, eval_seeds_locked
from lunarlab.nets import PolicyNet
from lunarlab.selfplay import ABLATIONS, SelfPlayConfig, SelfPlayNet

TINY = SelfPlayConfig(generations=2, steps_per_generation=2_400, episodes_per_round=8, demo_episodes=1,
                      buffer_size=5_000)


def nets(seed=0):
    torch.manual_seed(seed)
    return PolicyNet(), PolicyNet()


def test_config_validation_names_the_allowed_values():
    with pytest.raises(ValueError, match="pfsp"):
        SelfPlayConfig(opponents="best")
    with pytest.raises(ValueError, match="gate_share"):
        SelfPlayConfig(gate_share=0.4)
    with pytest.raises(ValueError, match="kl_weight"):
        SelfPlayConfig(kl_weight=-1.0)
    with pytest.raises(ValueError, match="not a training seed"):
        SelfPlayConfig(demo_seed_offset=EVAL_SEEDS[0])
    with pytest.raises(ValueError, match="unknown component"):
        SelfPlayConfig().without("everything")


def test_every_ablation_switches_off_exactly_its_component():
    base = SelfPlayConfig()
    for name, change in ABLATIONS.items():
        off = base.without(name)
        changed = {f.name for f in dataclasses.fields(base) if getattr(off, f.name) != getattr(base, f.name)}
        assert changed == set(change), name
    for term in ("td", "critic", "cross-entropy", "kl", "safety"):
        assert any(f"{term} loss" == name for name in ABLATIONS), term
    assert "competition" in ABLATIONS and "safety cost" in ABLATIONS


def test_training_distribution_leaves_suite_conditions_outside():
    rng = np.random.default_rng(0)
    for kind in selfplay.CONDITION_KINDS:
        for _ in range(20):
            assert selfplay.in_training_distribution(selfplay.draw_condition(kind, rng))
    outside = [name for name, p in ROBUSTNESS_SUITE.items() if not selfplay.in_training_distribution(p)]
    assert len(outside) >= 2
    assert not selfplay.in_training_distribution(Perturbation(wind_power=15.0, turbulence_power=1.5))
    with pytest.raises(ValueError, match="nominal"):
        selfplay.draw_condition("storm", rng)


def test_pfsp_prefers_even_opponents():
    w = selfplay.pfsp_weights([0.05, 0.5, 0.95])
    assert np.isclose(w.sum(), 1.0) and w[1] > w[0] and w[1] > w[2]
    assert np.allclose(selfplay.pfsp_weights([0.1, 0.9], "uniform"), [0.5, 0.5])
    assert np.allclose(selfplay.pfsp_weights([0.1, 0.5, 0.9], "last"), [0, 0, 1])
    with pytest.raises(ValueError, match="uniform"):
        selfplay.pfsp_weights([0.5], "greedy")


def test_beats_and_the_win_rate_matrix():
    a, b = np.array([10.0, 5.0, 3.0]), np.array([9.0, 5.0, 4.0])
    assert selfplay.beats(a, b).tolist() == [True, False, False]   # a tie is no win
    m = selfplay.win_rate_matrix(np.stack([a, b]))
    assert np.allclose(np.diag(m), 0) and np.isclose(m[0, 1], 1 / 3) and np.isclose(m[1, 0], 1 / 3)


def test_agent_flies_its_policy_and_keeps_a_critic():
    policy, critic = nets()
    agent = SelfPlayNet(policy, critic)
    obs = torch.randn(16, 8)
    assert torch.equal(agent(obs), policy(obs))
    again = selfplay.load_agent(agent.state_dict())
    assert torch.allclose(again(obs), agent(obs)) and torch.allclose(again.critic(obs), critic(obs))


def test_safety_cost_is_zero_when_calm_and_grows_with_danger():
    calm = np.array([0, 1.0, 0, -0.2, 0.0, 0, 0, 0])
    fast_low = np.array([0, 0.2, 0, -1.5, 0.0, 0, 0, 0])
    tilted = np.array([0, 1.0, 0, 0, 0.9, 0, 0, 0])
    cost = selfplay.safety_cost(np.stack([calm, fast_low, tilted]))
    assert cost[0] == 0 and cost[1] > 0.9 and cost[2] > 0.4


def _batch(n=32, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs, next_obs = torch.randn(n, 8, generator=g), torch.randn(n, 8, generator=g)
    action = torch.randint(0, 4, (n,), generator=g)
    ret, done = torch.randn(n, generator=g), (torch.rand(n, generator=g) < 0.2).float()
    discount = torch.full((n,), 0.97)
    danger = (torch.rand(n, generator=g) < 0.3).float()
    return (obs, action, ret, next_obs, done, discount, danger), (torch.randn(n, 8, generator=g), action)


def test_multi_objective_loss_weights_each_term():
    policy, value = nets()
    agent = SelfPlayNet(policy, value)
    batch, demo = _batch()
    zero = {f"{t}_weight": 0.0 for t in ("td", "critic", "ce", "kl", "safety", "entropy")}
    _, terms = selfplay.multi_objective_loss(agent, agent, agent, batch, demo, SelfPlayConfig())
    assert abs(terms["kl"]) < 1e-6   # the previous generation is the agent itself
    assert set(terms) == set(selfplay.LOSS_TERMS)
    sign = {"td": 1, "critic": 1, "ce": 1, "kl": 1, "safety": 1, "entropy": -1}
    key = {"td": "td", "critic": "critic", "ce": "cross-entropy", "kl": "kl", "safety": "safety",
           "entropy": "entropy"}
    for t in sign:
        only = SelfPlayConfig(**{**zero, f"{t}_weight": 1.0})
        loss, terms = selfplay.multi_objective_loss(agent, agent, agent, batch, demo, only)
        assert np.isclose(loss.item(), sign[t] * terms[key[t]], rtol=1e-5, atol=1e-6), t
    other = SelfPlayNet(*nets(1))
    _, terms = selfplay.multi_objective_loss(agent, agent, other, batch, demo, SelfPlayConfig())
    assert terms["kl"] > 0


def test_play_is_repeatable_and_refuses_locked_evaluation_seeds():
    policy, _ = nets()
    conds = [Perturbation(), Perturbation(wind_power=5.0)]
    a = selfplay.play(policy, [3, 4], conds)
    assert np.array_equal(a, selfplay.play(policy, [3, 4], conds))
    with pytest.raises(ValueError, match="as many conditions"):
        selfplay.play(policy, [3], conds)
    with eval_seeds_locked(), pytest.raises(Exception, match="evaluation seeds"):
        selfplay.play(policy, [EVAL_SEEDS[0]], [Perturbation()])


def test_training_runs_records_every_part_and_saves_weights_only():
    start, expert = nets()
    art = selfplay.train_selfplay(start, expert, TINY, progress=False)
    h = art["history"]
    assert h["generation"] == [0, 1, 2] and len(h["gate_share"]) == 3 and h["accepted"][0]
    assert len(art["league"]) == 1 + sum(h["accepted"][1:]) == h["league_size"]
    assert all(len(h[f"loss {t}"]) == len(h["loss_steps"]) > 0 for t in selfplay.LOSS_TERMS)
    assert len(h["opponent_counts"]) == 2 and sum(h["opponent_counts"][0]) > 0
    m = np.array(h["win_rate_matrix"])
    assert m.shape == (h["league_size"],) * 2
    buf = io.BytesIO()
    torch.save(art, buf)
    buf.seek(0)
    loaded = torch.load(buf, weights_only=True)
    agent = selfplay.load_agent(loaded["state_dict"])
    assert agent(torch.zeros(2, 8)).shape == (2, 4)
    # the gate: with a share of 1.0 nothing but an all-winning candidate joins; without it all join
    h_open = selfplay.train_selfplay(start, expert, dataclasses.replace(TINY, gate=False), progress=False)["history"]
    assert all(h_open["accepted"]) and h_open["league_size"] == 3


def test_no_competition_plays_no_opponents():
    start, expert = nets()
    cfg = dataclasses.replace(TINY.without("competition"), generations=1)
    h = selfplay.train_selfplay(start, expert, cfg, progress=False)["history"]
    assert sum(h["opponent_counts"][0]) == 0 and h["episode_wins"] == []


def test_exercise_checks_reject_known_wrong_answers():
    import torch.nn.functional as F

    from lunarlab import exercises

    def stub(*args):
        raise NotImplementedError

    assert exercises.check_pfsp_weights(selfplay.pfsp_weights)
    assert not exercises.check_pfsp_weights(stub)
    wrong_pfsp = [lambda p: np.ones_like(p) / len(p),                        # uniform
                  lambda p: (1 - p) / (1 - p).sum(),                          # hardest opponents only
                  lambda p: p * (1 - p) + 0.02,                               # not normalised
                  lambda p: (p * (1 - p)) / (p * (1 - p)).sum()]              # no floor (and 0/0)
    for fn in wrong_pfsp:
        with pytest.raises(exercises.ExerciseFailed):
            exercises.check_pfsp_weights(fn)
    assert exercises.check_kl_to_previous(selfplay.kl_to_previous)
    assert not exercises.check_kl_to_previous(stub)

    def reversed_kl(prev, cur):
        return selfplay.kl_to_previous(cur, prev)

    def summed(prev, cur):
        lp = F.log_softmax(prev, 1)
        return (lp.exp() * (lp - F.log_softmax(cur, 1))).sum()

    def on_logits(prev, cur):
        return (prev.softmax(1) * (prev - cur)).sum(1).mean()

    for fn in (reversed_kl, summed, on_logits):
        with pytest.raises(exercises.ExerciseFailed):
            exercises.check_kl_to_previous(fn)


def test_runs_trained_two_at_a_time_equal_runs_trained_alone(tmp_path, monkeypatch):
    monkeypatch.setenv("LUNARLAB_CACHE", str(tmp_path))
    start, expert = nets()
    one = dataclasses.replace(TINY, generations=1, gate=False)        # the trained generation is the champion
    configs = {"a": one, "b": dataclasses.replace(one, seed=1)}
    together = selfplay.load_selfplays(start, expert, configs, progress=False)   # trained in two workers
    assert list(together) == ["a", "b"] and len(list(tmp_path.glob("selfplay-*.pt"))) == 2
    monkeypatch.setenv("LUNARLAB_CACHE", str(tmp_path / "alone"))    # an empty cache: each run trained again,
    for name, config in configs.items():                              # alone, in this process
        agent, history, league = together[name]
        alone, alone_history, _ = selfplay.load_selfplay(start, expert, config, progress=False)
        for (k, v), w in zip(agent.state_dict().items(), alone.state_dict().values()):
            assert torch.equal(v, w), k
        assert history["accepted"] == alone_history["accepted"] and not agent.training
        assert len(league) == history["league_size"]
    first = together["a"][0].state_dict()
    assert not all(torch.equal(v, w) for v, w in zip(first.values(), together["b"][0].state_dict().values()))
