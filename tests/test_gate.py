import numpy as np
import pytest
import torch

from lunarlab import gate, selfplay
from lunarlab.nets import PolicyNet


def nets(n, seed=0):
    torch.manual_seed(seed)
    return [PolicyNet().eval() for _ in range(n)]


def test_win_shares_counts_wins_losses_and_near_ties():
    s = gate.win_shares(np.array([0.0, 1.0, -1.0, -2.0, 30.0, -40.0, 4.9, -6.0]), near=5.0)
    assert s["won"] == 3 / 8 and s["lost"] == 4 / 8 and s["exact ties"] == 1 / 8
    assert s["within 5"] == 5 / 8
    assert s["won by > 5"] == 1 / 8 and s["lost by > 5"] == 2 / 8


def test_gate_conditions_are_fixed_and_drawn_from_the_training_distribution():
    for kind in selfplay.CONDITION_KINDS:
        a, b = gate.gate_conditions(kind, 7), gate.gate_conditions(kind, 7)
        assert a == b and len(a) == 7
        assert all(selfplay.in_training_distribution(p) for p in a)
    assert gate.gate_conditions("wind", 3) != gate.gate_conditions("push", 3)


def test_gate_diagnosis_reads_the_champion_first():
    returns = {kind: np.array([[10.0, 20.0, 30.0], [11.0, 19.0, 130.0]]) for kind in selfplay.CONDITION_KINDS}
    table = gate.gate_diagnosis(returns, ["cand"], near=5.0, big=50.0)
    assert list(table.index.get_level_values("kind")) == [*selfplay.CONDITION_KINDS, "all kinds"]
    row = table.loc[("cand", "nominal")]
    assert row["won"] == pytest.approx(2 / 3) and row["lost"] == pytest.approx(1 / 3)
    assert row["within 5"] == pytest.approx(2 / 3) and row["won by > 50"] == 1 and row["lost by > 50"] == 0
    assert row["median diff"] == pytest.approx(1.0) and row["mean diff"] == pytest.approx(100 / 3)
    assert table.loc[("cand", "all kinds"), "won by > 50"] == 4
    with pytest.raises(ValueError, match="names"):
        gate.gate_diagnosis(returns, ["a", "b"])
    pooled = gate.pooled_diffs(returns)
    assert np.allclose(pooled["wind"], [1.0, -1.0, 100.0])


def test_gate_returns_fly_the_same_episodes_and_are_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("LUNARLAB_CACHE", str(tmp_path))
    champion, cand = nets(2)
    seeds = selfplay.GATE_SEEDS[:3]
    r = gate.gate_returns(champion, [champion, cand], seeds)
    for kind in selfplay.CONDITION_KINDS:
        assert r[kind].shape == (3, 3)
        assert np.array_equal(r[kind][0], r[kind][1])   # the same net on the same episodes: exact ties
    assert len(list(tmp_path.glob("gate-flights-*.pt"))) == 1
    again = gate.gate_returns(champion, [champion, cand], seeds)
    assert all(np.array_equal(r[k], again[k]) for k in r)
    assert np.array_equal(r["push"][2], selfplay.play(cand, seeds, gate.gate_conditions("push", 3)))


def test_gate_flights_keep_outcomes_touchdowns_and_reward_parts(tmp_path, monkeypatch):
    monkeypatch.setenv("LUNARLAB_CACHE", str(tmp_path))
    champion, cand = nets(2, seed=1)
    flights = gate.gate_flights(champion, [cand], selfplay.GATE_SEEDS[:3])
    for f in flights.values():
        assert set(f) == set(gate.FLIGHT_FIELDS) and all(a.shape == (2, 3) for a in f.values())
        parts = sum(f[p] for p in gate.REWARD_PARTS)
        assert np.allclose(parts, f["return"], atol=1e-3)          # the parts add up to the return
        assert set(np.unique(f["landed"])) <= {0.0, 1.0}
        assert ((f["touchdown step"] == -1) | (f["touchdown step"] >= 0)).all()
        assert (f["main engine"] <= 0).all() and (f["side engines"] <= 0).all()


def test_near_tie_costs_average_only_pairs_that_both_land_nearly_tied():
    base = {f: np.zeros((2, 4)) for f in gate.FLIGHT_FIELDS}
    base["landed"][:] = 1.0
    base["landed"][1, 3] = 0.0                                   # seed 3: the candidate did not land
    base["return"][1] = [-1.0, -3.0, 40.0, 0.5]                  # seed 2: not a near-tie
    base["main engine"][1] = [-0.6, -0.9, 30.0, 0.0]
    base["touchdown step"][1] = [4.0, 6.0, -50.0, 0.0]
    table = gate.near_tie_costs({"nominal": base}, ["cand"], near=5.0)
    row = table.loc["cand"]
    assert list(table.index) == ["cand", "all candidates"]
    assert table.loc["all candidates"].equals(row)               # one candidate: the pool is its own pairs
    assert row["pairs"] == 2
    assert row["return"] == pytest.approx(-2.0) and row["main engine"] == pytest.approx(-0.75)
    assert row["touchdown step"] == pytest.approx(5.0) and row["distance"] == 0.0
    with pytest.raises(ValueError, match="names"):
        gate.near_tie_costs({"nominal": base}, ["a", "b"])


def test_scored_labels_results_and_caches_them(tmp_path, monkeypatch):
    monkeypatch.setenv("LUNARLAB_CACHE", str(tmp_path))
    (net,) = nets(1, seed=3)
    suite = {"gravity -7": selfplay.Perturbation(gravity=-7.0)}
    seeds = selfplay.DEV_SEEDS[:2]
    results, nominal = gate.scored(net, "tiny-variant", "tiny", seeds, suite)
    assert list(results) == ["gravity -7"] and results["gravity -7"].name == "tiny" and nominal.name == "tiny"
    assert results["gravity -7"].n == 2 and nominal.n == 2
    assert len(list(tmp_path.glob("eval-tiny-variant-*.pt"))) == 2
    again, _ = gate.scored(net, "tiny-variant", "tiny", seeds, suite)
    assert np.array_equal(again["gravity -7"].returns, results["gravity -7"].returns)


def test_other_definitions_treat_pairs_within_the_margin_as_ties():
    returns = {"nominal": np.array([[0.0, 0.0, 0.0, 0.0], [1.0, -1.0, -3.0, 20.0]])}
    t = gate.other_definitions(returns, margins=(0.0, 2.0), names=["c"])
    assert t.loc[("c", 0.0), "decided"] == 1.0 and t.loc[("c", 0.0), "won of decided"] == 0.5
    row = t.loc[("c", 2.0)]
    assert row["decided"] == 0.5 and row["decided seeds"] == 2
    assert row["won + half the ties"] == pytest.approx(0.25 + 0.25) and row["won of decided"] == 0.5
