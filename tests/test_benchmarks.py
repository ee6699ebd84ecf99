"""Benchmarks tune on development seeds: their ablation path never flies an evaluation seed."""

import importlib.util

import pytest
from gymnasium.envs.box2d.lunar_lander import LunarLander

from lunarlab.book import ROOT
from lunarlab.dqn import DQNConfig
from lunarlab.envs import DEV_SEEDS, EVAL_SEEDS


def load_benchmark(name):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def reset_seeds(monkeypatch, tmp_path):
    """Every seed any LunarLander is reset with, while the test runs (with its own cache)."""
    monkeypatch.setenv("LUNARLAB_CACHE", str(tmp_path))
    seen = []
    original = LunarLander.reset

    def spy(self, *, seed=None, options=None):
        seen.append(seed)
        return original(self, seed=seed, options=options)

    monkeypatch.setattr(LunarLander, "reset", spy)
    return seen


def test_dqn_ablation_path_never_touches_eval_seeds(reset_seeds):
    bench = load_benchmark("dqn_expert")
    tiny = DQNConfig(total_steps=1_600, learning_starts=400, n_envs=4, buffer_size=1_000, batch_size=32,
                     eval_start=800, eval_every=800)
    rows = bench.ablation_rows([0], episodes=3, names=["1-step returns"], base=tiny, progress=False)
    assert [r["variant"] for r in rows] == ["default recipe", "1-step returns"]
    assert "vs_default" in rows[1] and len(rows[1]["vs_default_ci"]) == 2
    used = {s for s in reset_seeds if s is not None}
    assert used and not used & set(EVAL_SEEDS), "an ablation flew a held-out evaluation seed"
    assert set(DEV_SEEDS[:3]) <= used


def test_dagger_benchmark_scores_on_dev_seeds():
    bench = load_benchmark("dagger_students")
    assert set(bench.score_seeds(5)) <= set(DEV_SEEDS)


def test_rescue_search_flies_only_the_dev_seed_it_is_given(reset_seeds):
    import numpy as np

    from lunarlab.envs import ROBUSTNESS_SUITE
    from lunarlab.rollout import heuristic_policy

    bench = load_benchmark("rescue")
    found = bench.sequence_search(heuristic_policy, DEV_SEEDS[3], ROBUSTNESS_SUITE["push 3"], horizon=5,
                                  population=4, rounds=2, rng=np.random.default_rng(0))
    assert set(found) == {"saved", "round", "best return"} and 1 <= found["round"] <= 2
    used = {s for s in reset_seeds if s is not None}
    assert used == {DEV_SEEDS[3]}


def test_selfplay_benchmark_reads_near_ties_on_the_gate_seeds_only(reset_seeds):
    import torch
    from lunarlab.nets import PolicyNet
    from lunarlab.selfplay import GATE_SEEDS

    bench = load_benchmark("selfplay")
    torch.manual_seed(0)
    start, cand = PolicyNet().eval(), PolicyNet().eval()
    assert bench.near_ties([start]) == {"near ties": "no candidate joined"}
    row = bench.near_ties([start, cand])
    assert set(row) == {"near ties: return", "main engine", "touchdown steps later"}
    assert reset_seeds and set(reset_seeds) <= set(GATE_SEEDS)


def test_selfplay_benchmark_set_changes_fields_and_rejects_bad_ones():
    bench = load_benchmark("selfplay")
    assert bench.changed_fields(["reset_on_reject=False", "safety_cost=0.0"]) == {"reset_on_reject": False,
                                                                                  "safety_cost": 0.0}
    for bad in (["reset_on_reject"], ["no_such_field=1"], ["safety_cost=zero"]):
        with pytest.raises(SystemExit):
            bench.changed_fields(bad)


def test_mcts_bar_pass_rate_counts_draws_whose_lower_bound_clears_the_floor():
    import numpy as np

    bench = load_benchmark("mcts")
    harmless = np.zeros(300)
    assert bench.bar_pass_rate(harmless, draws=20) == 1.0
    lossy = np.r_[np.zeros(280), np.full(20, -500.0)]          # 1 in 15 flights lost: a draw holds ~7
    assert bench.bar_pass_rate(lossy, draws=20) == 0.0
    with pytest.raises(ValueError, match="more than 100"):
        bench.bar_pass_rate(harmless[:100])
