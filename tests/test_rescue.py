"""One window of changed actions: which lost flights it saves, and the table's bookkeeping."""

import numpy as np
import pandas as pd
import pytest
import torch

from lunarlab import agents, rescue
from lunarlab.envs import DEV_SEEDS, ROBUSTNESS_SUITE
from lunarlab.nets import PolicyNet
from lunarlab.rollout import heuristic_policy, run_episode

WIND = ROBUSTNESS_SUITE["wind 15, turbulence 1.5"]


def test_a_window_replaces_exactly_its_steps():
    own = run_episode(heuristic_policy, DEV_SEEDS[0])
    changed = run_episode(rescue.with_window(heuristic_policy, 5, 3, 2), DEV_SEEDS[0])
    assert np.array_equal(changed.actions[:5], own.actions[:5])
    assert (changed.actions[5:8] == 2).all() and (own.actions[5:8] != 2).any()
    untouched = run_episode(rescue.with_window(heuristic_policy, 5, 0, 0), DEV_SEEDS[0])
    assert np.array_equal(untouched.actions, own.actions)
    opening = run_episode(rescue.with_actions(heuristic_policy, 0, [1, 3, 2]), DEV_SEEDS[0])
    assert opening.actions[:3].tolist() == [1, 3, 2]


def test_a_window_rejects_bad_arguments_and_batches():
    with pytest.raises(ValueError, match="actions"):
        rescue.with_window(heuristic_policy, 0, 1, 4)
    with pytest.raises(ValueError, match=">= 0"):
        rescue.with_window(heuristic_policy, -1, 1, 0)
    with pytest.raises(ValueError, match=">= 0"):
        rescue.with_window(heuristic_policy, 0, -1, 0)
    with pytest.raises(ValueError, match="one episode"):
        rescue.with_window(heuristic_policy, 0, 1, 0)(np.zeros((2, 8), np.float32))
    with pytest.raises(ValueError, match="tries"):
        rescue.rescue(heuristic_policy, DEV_SEEDS[0], None, tries=0)


def test_a_saved_flight_lands_when_replayed_with_its_window():
    # the heuristic crashes this seed in strong wind; one of 8 windows lands it
    seed = DEV_SEEDS[6]
    rng = np.random.default_rng(0)
    result = rescue.rescue(heuristic_policy, seed, WIND, tries=8, rng=rng)
    assert result["outcome"] == "crashed" and result["saved"] and 1 <= result["tries flown"] <= 8
    start, length, action = result["saved by"]
    assert start < result["steps"] and 1 <= length <= rescue.MAX_WINDOW
    replay = run_episode(rescue.with_window(heuristic_policy, start, length, action), seed, perturbation=WIND)
    assert replay.outcome == "landed" and result["best return"] >= replay.ret > result["return"]
    # the windows before the one that landed did not land; all 8 were drawn, however many were flown
    again = np.random.default_rng(0)
    drawn = [(int(again.integers(0, result["steps"] - 1)), int(again.integers(1, rescue.MAX_WINDOW + 1)),
              int(again.integers(rescue.N_ACTIONS))) for _ in range(8)]
    assert drawn[result["tries flown"] - 1] == (start, length, action)
    for window in drawn[:result["tries flown"] - 1]:
        episode = run_episode(rescue.with_window(heuristic_policy, *window), seed, perturbation=WIND)
        assert episode.outcome != "landed"
    assert rng.integers(1 << 30) == again.integers(1 << 30)


def test_the_table_lists_only_lost_flights_and_is_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("LUNARLAB_CACHE", str(tmp_path))
    torch.manual_seed(0)
    net = PolicyNet().eval()     # an untrained pilot loses every flight
    suite = {"push 3": ROBUSTNESS_SUITE["push 3"], "wind 15": WIND}
    table = rescue.rescue_table(net, DEV_SEEDS[:3], suite, tries=2)
    assert len(table) == 6 and set(table["condition"]) == set(suite)
    assert (table["outcome"] != "landed").all() and (table["tries"] == 2).all()
    monkeypatch.setattr(rescue, "rescue", lambda *a, **k: pytest.fail("the cached table was flown again"))
    again = rescue.rescue_table(net, DEV_SEEDS[:3], suite, tries=2)
    pd.testing.assert_frame_equal(table, again)


def test_the_summary_counts_per_condition_and_in_total():
    table = pd.DataFrame({"condition": ["a", "a", "b"], "saved": [True, False, True]})
    room = rescue.rescue_summary(table, ["b", "c", "a"])
    assert list(room.index) == ["b", "c", "a", "suite"]
    assert room.loc["a"].tolist() == [2, 1, 1] and room.loc["c"].tolist() == [0, 0, 0]
    assert room.loc["suite"].tolist() == [3, 2, 1]


def test_a_rule_reads_the_legs_and_the_speed_in_world_units():
    obs = np.zeros((4, 8), np.float32)
    obs[:, 6:8] = [[1, 1], [1, 0], [1, 1], [1, 1]]
    obs[2, 2] = 0.6 / rescue.world_velocity(np.eye(8, dtype=np.float32)[2])[0]   # 0.6 units/s sideways
    obs[3, 5] = 0.3 * 20 / rescue.FPS                                              # turning at 0.3 rad/s
    assert rescue.both_flags(obs).tolist() == [True, False, True, True]
    assert rescue.standing_still(obs).tolist() == [True, False, False, False]
    assert np.isclose(np.linalg.norm(rescue.world_velocity(obs[2])), 0.6)


def test_engines_cut_does_nothing_only_where_its_rule_holds():
    def low(obs):                # below half the starting height: where the heuristic still fires
        return obs[..., 1] < 0.7

    own = run_episode(heuristic_policy, DEV_SEEDS[0])
    cut = run_episode(rescue.engines_cut(heuristic_policy, low), DEV_SEEDS[0])
    first = int(np.flatnonzero(low(own.observations))[0])
    assert np.array_equal(cut.actions[:first], own.actions[:first])     # the same flight until the rule holds
    assert (own.actions[low(own.observations[:-1])] != 0).any()
    held = low(cut.observations[:-1])                                   # the states each action was taken in
    assert (cut.actions[held] == 0).all()
    assert (cut.actions[~held] == heuristic_policy(cut.observations[:-1][~held]).argmax(1)).all()


def test_a_cut_suite_is_cached_and_takes_only_this_modules_rules(tmp_path, monkeypatch):
    monkeypatch.setenv("LUNARLAB_CACHE", str(tmp_path))
    torch.manual_seed(0)
    net = PolicyNet().eval()
    suite = {"wind 15": WIND}
    with pytest.raises(ValueError, match="not a rule of lunarlab.rescue"):
        rescue.engines_cut_suite(net, lambda obs: obs[..., 6] == 1, "net", DEV_SEEDS[:2], suite)
    result = rescue.engines_cut_suite(net, rescue.standing_still, "net, cut", DEV_SEEDS[:2], suite)["wind 15"]
    assert result.name == "net, cut" and result.seeds == tuple(DEV_SEEDS[:2])
    assert result.outcomes == tuple(e.outcome for e in (
        run_episode(rescue.engines_cut(net, rescue.standing_still), s, perturbation=WIND) for s in DEV_SEEDS[:2]))
    monkeypatch.setattr(agents, "evaluate", lambda *a, **k: pytest.fail("flown again"))
    again = rescue.engines_cut_suite(net, rescue.standing_still, "net, cut", DEV_SEEDS[:2], suite)["wind 15"]
    assert again.outcomes == result.outcomes and np.array_equal(again.returns, result.returns)
