"""Benchmarks tune on development seeds: their ablation path never flies an evaluation seed."""

import dataclasses
import importlib.util
import sys

import pytest
from gymnasium.envs.box2d.lunar_lander import LunarLander

from lunarlab.book import ROOT
from lunarlab.dqn import DQNConfig
from lunarlab.envs import DEV_SEEDS, EVAL_SEEDS


def load_benchmark(name):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module        # dataclasses look their module up there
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


def test_finetune_widened_network_starts_as_the_expert_and_inputs_say_what_they_claim():
    import numpy as np
    import torch
    from lunarlab.envs import make_env
    from lunarlab.nets import PolicyNet

    bench = load_benchmark("finetune")
    torch.manual_seed(0)
    net = PolicyNet().eval()
    wide = bench.widened(net, 12).eval()
    obs = torch.randn(64, 8)
    with torch.no_grad():
        assert torch.equal(wide(torch.cat([obs, torch.randn(64, 12)], 1)), net(obs))

    env = make_env({"wind_power": 15.0, "turbulence_power": 1.5})
    history, oracle = bench.Inputs("history"), bench.Inputs("oracle")
    o = env.reset(seed=DEV_SEEDS[0])[0]
    x = history.first(env, o)
    assert x.shape == (20,) and not x[8:].any()                    # no change and no action yet
    winds = [oracle.first(env, o)]
    for _ in range(20):
        o2, *_ = env.step(2)
        x = history.next(env, o2, 2)
        winds.append(oracle.next(env, o2, 2))
        np.testing.assert_allclose(x[8:16], o2 - o, rtol=0, atol=1e-6)
        assert x[16:].tolist() == [0, 0, 1, 0]
        o = o2
    winds = np.array(winds)
    assert winds.shape == (21, 10) and np.ptp(winds[:, 8]) > 0 and np.abs(winds[:, 8:]).max() <= 1.5
    calm = make_env(None)
    assert not bench.Inputs("oracle").first(calm, calm.reset(seed=DEV_SEEDS[0])[0])[8:].any()
    with pytest.raises(ValueError, match="unknown inputs"):
        bench.Inputs("future")
    for bad in ({"inputs": "future"}, {"steps": 1000, "every": 300}, {"every": 0}, {"crash_cost": -1.0},
                {"crash_cost": float("nan")}, {"average": 1.0}, {"average": -0.1}):
        with pytest.raises(ValueError):
            bench.FineTune(**bad)


def test_finetune_flies_like_run_episodes_and_trains_on_dev_seeds_only(reset_seeds):
    import numpy as np
    import torch
    from lunarlab import gate
    from lunarlab.envs import ROBUSTNESS_SUITE
    from lunarlab.evaluate import evaluate, evaluate_suite
    from lunarlab.nets import PolicyNet
    from lunarlab.rollout import run_episodes

    bench = load_benchmark("finetune")
    torch.manual_seed(1)
    expert = PolicyNet().eval()                      # any network: the test's cache holds no trained expert
    seeds = DEV_SEEDS[:3]
    push = ROBUSTNESS_SUITE["push 3"]
    ours = bench.fly(expert, "none", seeds, push)
    theirs = evaluate(expert, "expert", seeds, push).episodes
    for a, b in zip(ours, theirs):
        assert np.array_equal(a.actions, b.actions) and a.outcome == b.outcome and a.ret == b.ret

    cfg = bench.FineTune(inputs="history", steps=800, every=400, learning_starts=400, buffer_size=1_000,
                         batch_size=32)
    nets = []
    bench.fine_tune(expert, cfg, lambda step, net: nets.append((step, net)), progress=False)
    assert [s for s, _ in nets] == [400, 800]
    first = nets[-1][1].body[0].weight
    assert first.shape == (128, 20) and first[:, 8:].abs().sum() > 0   # the new inputs are learned from
    row = bench.summary_row([{"inputs": "history", "seed": 0, "steps": s, "suite failures": f, "bar met": s == 200,
                              "gate accepts": s >= 300}
                             for s, f in ((100, 60), (200, 40), (300, 50), (400, 70))], expert_failures=100)
    assert row["median suite failures, second half"] == 60 and row["best checkpoint"]["steps"] == 200
    assert row["failures met (median)"] is False
    assert row["checkpoints meeting the whole bar"] == [200] and row["checkpoints the gate accepts"] == [300, 400]

    # one condition per seed, as run_episodes takes them; the gate row of a net against itself
    conditions = [ROBUSTNESS_SUITE["push 3"], None, ROBUSTNESS_SUITE["gravity -7"]]
    ours = bench.fly(expert, "none", seeds, conditions)
    theirs = run_episodes(expert, seeds, conditions)
    assert all(np.array_equal(a.actions, b.actions) and a.ret == b.ret for a, b in zip(ours, theirs))
    with pytest.raises(ValueError, match="one perturbation per seed"):
        bench.fly(expert, "none", seeds, conditions[:2])
    refs = {"seeds": seeds, "gate seeds": bench.gate_seeds(), "expert suite": evaluate_suite(expert, "expert", seeds),
            "start suite": evaluate_suite(expert, "start", seeds), "start nominal": evaluate(expert, "start", seeds),
            "start gate": {kind: r[0] for kind, r in gate.gate_returns(expert, []).items()}}
    same = bench.checkpoint_row(bench.FineTune(), 0, expert, refs, 0.0)    # the start against itself
    assert same["gate: won"] == same["suite: won"] == 0 and same["gate accepts"] is False   # a tie is no win
    assert same["bar: suite: fine-tuned (none) - start"] == "+0.0 [+0.0, +0.0]" and same["bar met"] is False
    assert same["suite failures"] == sum(r.failures for r in refs["start suite"].values())
    assert bench.summary_row([same], 10)["median suite failures, second half"] == same["suite failures"]
    used = {s for s in reset_seeds if s is not None}
    assert used and not used & set(EVAL_SEEDS)


def test_finetune_crash_cost_is_paid_on_crashes_only(reset_seeds, monkeypatch):
    import torch
    from lunarlab.nets import PolicyNet

    bench = load_benchmark("finetune")
    stored = []

    class Recording(bench.NStepWriter):
        def step(self, obs, action, reward, next_obs, terminated, truncated):
            stored.append((reward, terminated))
            super().step(obs, action, reward, next_obs, terminated, truncated)

    monkeypatch.setattr(bench, "NStepWriter", Recording)
    torch.manual_seed(0)
    cfg = bench.FineTune(steps=800, every=800, learning_starts=800, crash_cost=50.0)
    bench.fine_tune(PolicyNet().eval(), cfg, lambda step, net: None, progress=False)
    ends = [r for r, term in stored if term]
    assert -150.0 in ends and all(r in (-150.0, 100.0) for r in ends)   # untrained, it crashes; a landing pays nothing


def test_finetune_average_checkpoints_the_moving_average_not_the_network(reset_seeds):
    import torch
    from lunarlab.nets import PolicyNet

    bench = load_benchmark("finetune")
    torch.manual_seed(0)
    start = PolicyNet().eval()
    small = dict(steps=800, every=800, learning_starts=400, buffer_size=1_000, batch_size=32)
    nets = {}
    for average in (0.0, 1e-9):        # 1e-9: the average has barely moved from the start
        bench.fine_tune(start, bench.FineTune(**small, average=average),
                        lambda step, net: nets.update({average: net}), progress=False)
    moved = [(a - b).abs().max().item() for a, b in zip(nets[0.0].parameters(), start.parameters())]
    averaged = [(a - b).abs().max().item() for a, b in zip(nets[1e-9].parameters(), start.parameters())]
    assert max(moved) > 1e-3 and max(averaged) < 1e-6


def test_finetune_decay_takes_the_step_size_linearly_to_zero():
    bench = load_benchmark("finetune")
    plain = bench.FineTune(steps=1600, every=800, lr=2e-4)
    decayed = dataclasses.replace(plain, decay=True)
    assert [bench.step_size(plain, s) for s in (0, 800, 1600)] == [2e-4] * 3
    assert [bench.step_size(decayed, s) for s in (0, 400, 800, 1600)] == pytest.approx([2e-4, 1.5e-4, 1e-4, 0.0])


def test_mcts_benchmark_recipe_changes_one_setting_and_refuses_bad_ones():
    from lunarlab.mcts import SELF_PLAY

    bench = load_benchmark("mcts")
    assert bench.recipe([]) == SELF_PLAY
    changed = bench.recipe(["episodes=16", "trained_temperature=none", "mcts.simulations=8", "mcts.reuse=false"])
    assert (changed.episodes, changed.trained_temperature) == (16, None)
    assert (changed.mcts.simulations, changed.mcts.reuse, changed.mcts.root_noise) == (8, False, SELF_PLAY.mcts.root_noise)
    assert changed.target_temperature == SELF_PLAY.target_temperature
    for bad, says in [("bogus=1", "FIELD=VALUE"), ("episodes", "FIELD=VALUE"), ("seed=3", "--self-play"),
                      ("mcts.seed=3", "--self-play"), ("episodes=x", "invalid literal"),
                      ("generations=9", "1..6"), ("mcts.reuse=maybe", "maybe"),
                      ("mcts.solver_iterations=3", "cannot set")]:
        with pytest.raises(SystemExit, match=says):
            bench.recipe([bad])


@pytest.mark.parametrize("argv, message", [
    (["--planner-value", "32"], "--planner-value takes"),
    (["--self-play", "0", "--planner-value", "0"], "--planner-value takes"),
    (["--repeats", "1", "0"], "--repeats and --strong-repeats take"),
    (["--repeats", "4", "--repeat-budget", "0"], "--repeats and --strong-repeats take"),
    (["--strong", "10", "--strong-repeats", "0"], "--repeats and --strong-repeats take"),
    (["--strong", "10", "--margins", "2", "-1"], "--margins take"),
    (["--weak-variants", "gamma=1.5"], "must lie in"),
    (["--weak-variants", "simulations=64"], "--weak-variants take"),
    (["--weak-variants", "gamma"], "--weak-variants take"),
    (["--weak-variants", "search_in_contact=maybe"], "--weak-variants 'search_in_contact=maybe'")])
def test_mcts_benchmark_stops_on_bad_planner_value_repeats_margins_or_variants_before_any_run(monkeypatch, argv, message):
    bench = load_benchmark("mcts")
    monkeypatch.setattr("sys.argv", ["mcts.py", *argv])
    monkeypatch.setattr(bench, "run", lambda args: pytest.fail(f"ran despite {argv}"))
    with pytest.raises(SystemExit, match=message):
        bench.main()


def test_rescue_planner_rows_fly_only_the_dev_seeds_they_are_given(reset_seeds):
    import torch

    from lunarlab.envs import ROBUSTNESS_SUITE
    from lunarlab.nets import PolicyNet

    bench = load_benchmark("rescue")
    torch.manual_seed(0)
    expert, dagger = PolicyNet().eval(), PolicyNet().eval()
    reset_seeds.clear()
    lines = bench.planner_rows(expert, dagger, DEV_SEEDS[5:7], [1, 2], 0.0, {"push 3": ROBUSTNESS_SUITE["push 3"]})
    assert [line["condition"] for line in lines] == ["push 3", "suite"]
    assert set(lines[0]) == {"condition", "expert", "DAgger", "planner, 1 simulations", "planner, 2 simulations"}
    assert all(0 <= lines[0][k] <= 2 for k in lines[0] if k != "condition")
    assert lines[1]["bar: at most"] == lines[1]["expert"] // 2 and lines[1]["override margin"] == 0.0
    used = {s for s in reset_seeds if s is not None}
    assert set(DEV_SEEDS[5:7]) <= used and not used & set(EVAL_SEEDS)


def test_finetune_kinds_weights_the_training_conditions(reset_seeds, monkeypatch):
    import torch
    from lunarlab.nets import PolicyNet

    bench = load_benchmark("finetune")
    drawn = []
    make_env = bench.make_env
    monkeypatch.setattr(bench, "make_env", lambda p=None: drawn.append(p) or make_env(p))
    torch.manual_seed(0)
    cfg = bench.FineTune(steps=800, every=800, learning_starts=800, kinds=(0.0, 0.0, 0.0, 1.0))
    bench.fine_tune(PolicyNet().eval(), cfg, lambda step, net: None, progress=False)
    assert len(drawn) > 8 and all(p.push > 0 and p.wind_power == 0 and p.gravity == -10.0 for p in drawn)
    for bad in ((1.0, 1.0, 1.0), (0.0, 0.0, 0.0, 0.0), (1.0, -1.0, 1.0, 1.0), (1.0, float("nan"), 1.0, 1.0)):
        with pytest.raises(ValueError, match="kinds"):
            bench.FineTune(kinds=bad)


def test_finetune_counts_the_hovered_flights_whose_leg_flag_was_wrong():
    import numpy as np
    from lunarlab.contacts import replay_contacts
    from lunarlab.evaluate import from_episodes
    from lunarlab.rollout import heuristic_policy, run_episode

    bench = load_benchmark("finetune")
    slid = run_episode(heuristic_policy, 8)          # training seed 8: a foot on a seam reads 0 for a long while
    wrong = replay_contacts(slid).groupby("step")["wrong"].any().to_numpy()
    run = np.flatnonzero(np.convolve(wrong, np.ones(50), "valid") == 50)[0]   # 50 wrong steps in a row start here
    cut = run + 50                                   # the flight cut there, as if its time ran out: hovered
    hovered = dataclasses.replace(slid, observations=slid.observations[:cut + 1], actions=slid.actions[:cut],
                                  rewards=slid.rewards[:cut], terminated=False, truncated=True)
    early = dataclasses.replace(hovered, observations=slid.observations[:run + 1], actions=slid.actions[:run],
                                rewards=slid.rewards[:run])           # cut before it: a hover on true flags
    result = from_episodes([hovered, early, slid], "heuristic", None)
    assert [e.outcome for e in result.episodes] == ["hovered", "hovered", "landed"]
    assert bench.hovered_on_a_wrong_flag(result, None, last=50) == 1


def test_finetune_pilot_lowers_the_main_engine_only_high_in_the_air_and_stands_still_on_a_flag():
    import numpy as np
    from lunarlab.envs import ROBUSTNESS_SUITE
    from lunarlab.evaluate import evaluate
    from lunarlab.nets import PolicyNet

    bench = load_benchmark("finetune")
    q = np.array([[0.0, 0.0, 1.0, 0.0]] * 4)          # the main engine best by 1 point
    obs = np.zeros((4, 8), np.float32)
    obs[:, 1] = [1.0, 0.1, 1.0, 0.0]                   # high, low, high, on the ground
    obs[2, 2] = 1.0                                    # moving fast sideways
    obs[2:, 6] = 1                                     # a leg flag up
    assert bench.Pilot().actions(q, obs).tolist() == [2, 2, 2, 2] and bench.Pilot().name == "argmax"
    # lowered by 1.5 in the air above 0.5 only: the first flight; the leg flag keeps the third's engine
    assert bench.Pilot(1.5, 0.5).actions(q, obs).tolist() == [0, 2, 2, 2]
    assert bench.Pilot(0.5, 0.5).actions(q, obs).tolist() == [2, 2, 2, 2]      # not lowered enough
    # standing still on one flag: nothing; the third moves too fast to stand still
    still = bench.Pilot(still=True)
    assert still.actions(q, obs).tolist() == [2, 2, 2, 0] and still.name == "still"
    assert bench.Pilot(2, 0.25, still=True).name == "margin 2 above 0.25, still"
    for bad in (dict(margin=-1.0), dict(margin=float("nan")), dict(height=float("inf"))):
        with pytest.raises(ValueError, match="Pilot"):
            bench.Pilot(**bad)

    import torch
    torch.manual_seed(0)
    net = PolicyNet().eval()
    with torch.no_grad():
        net.body[-1].bias[2] += 5.0                    # the main engine best nearly everywhere, by less than 10
    seeds = DEV_SEEDS[:2]
    push = ROBUSTNESS_SUITE["push 2"]
    plain = evaluate(net, "net", seeds, push).episodes
    flown = bench.fly(net, "none", seeds, push, bench.Pilot(10.0, -5.0))       # never the main engine in the air
    for e, p in zip(flown, plain):
        in_air = (e.observations[:-1, 6] == 0) & (e.observations[:-1, 7] == 0)
        assert not np.any(e.actions[in_air] == 2)
    assert all(np.mean(p.actions == 2) > 0.5 for p in plain)       # which the plain argmax fires
    assert bench.margin_pair("2,0.25") == (2.0, 0.25)
    import argparse
    with pytest.raises(argparse.ArgumentTypeError, match="pair M,H"):
        bench.margin_pair("2")


def test_finetune_first_seed_moves_the_suite_and_the_gate_onto_fresh_development_seeds():
    from lunarlab.envs import dev_seeds
    from lunarlab.selfplay import GATE_SEEDS

    bench = load_benchmark("finetune")
    assert bench.gate_seeds() == list(GATE_SEEDS)                     # the benchmark's rows: chapter 6's gate
    fresh = bench.gate_seeds(100)
    assert fresh == dev_seeds(len(GATE_SEEDS), start=100) and not set(fresh) & set(dev_seeds(100))
    with pytest.raises(ValueError, match="development seeds"):
        bench.gate_seeds(990)
    import subprocess
    import sys
    out = subprocess.run([sys.executable, str(bench.__file__), "--first-seed", "950"], capture_output=True, text=True)
    assert out.returncode == 2 and "start=950" in out.stderr                   # refused before anything trains
