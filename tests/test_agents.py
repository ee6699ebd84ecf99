"""The registry of the course's agents: names, hooks for later chapters, cached evaluations."""

import importlib.machinery
import sys
import types

import numpy as np
import pytest

from lunarlab import agents
from lunarlab.envs import Perturbation, dev_seeds
from lunarlab.evaluate import evaluate
from lunarlab.rollout import heuristic_policy

SEEDS = dev_seeds(6)


@pytest.fixture
def tmp_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LUNARLAB_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_registry_names_every_agent_of_the_course_in_order():
    assert list(agents.AGENTS) == ["heuristic", "expert", "bc", "dagger", "selfplay", "mcts-dagger", "mcts-net"]
    assert {"heuristic", "expert", "bc", "dagger"} <= set(agents.available())
    assert agents.spec("selfplay").provider == "lunarlab.selfplay"
    assert agents.spec("mcts-net").provider == agents.spec("mcts-dagger").provider == "lunarlab.mcts"
    labels = [s.label for s in agents.AGENTS.values()]
    assert len(set(labels)) == len(labels)


@pytest.mark.parametrize("bad", ["dqn", "DAgger", "", "mcts"])
def test_unknown_names_list_the_allowed_ones(bad):
    with pytest.raises(ValueError, match="allowed are heuristic, expert, bc, dagger, selfplay"):
        agents.load(bad)


def test_heuristic_costs_nothing_and_its_evaluation_is_cached(tmp_cache):
    h = agents.load("heuristic")
    assert h.cost == agents.TrainingCost() and h.label == "heuristic"
    first = h.evaluate(SEEDS)
    assert len(list(tmp_cache.glob("eval-heuristic-*.pt"))) == 1
    again = h.evaluate(SEEDS)
    direct = evaluate(heuristic_policy, "heuristic", SEEDS)
    for r in (first, again):
        assert r.seeds == tuple(SEEDS) and r.outcomes == direct.outcomes
        np.testing.assert_allclose(r.returns, direct.returns)
    windy = h.evaluate(SEEDS, {"wind_power": 10.0, "turbulence_power": 1.0})
    assert windy.perturbation == Perturbation(wind_power=10.0, turbulence_power=1.0)
    assert len(list(tmp_cache.glob("eval-heuristic-*.pt"))) == 2    # the condition is part of the key
    assert not np.allclose(windy.returns, first.returns)


@pytest.fixture
def fake_provider(monkeypatch):
    """A provider module for 'selfplay' and 'mcts-dagger' that flies the heuristic."""
    calls = []

    def planner_eval(seeds, perturbation):
        calls.append(tuple(seeds))
        return evaluate(heuristic_policy, "MCTS (DAgger prior)", seeds, perturbation)

    def course_agent(name, load, progress=True):
        if name == "selfplay":
            return {"policy": heuristic_policy, "fingerprint": "fake-selfplay",
                    "cost": {"env_steps": 1234, "expert_labels": 0, "minutes": 1.5}}
        return {"policy": None, "fingerprint": "fake-planner", "cost": {"simulated_steps": 99},
                "evaluate": planner_eval, "max_seeds": 3}

    for module_name in ("lunarlab.selfplay", "lunarlab.mcts"):
        module = types.ModuleType(module_name)
        module.__spec__ = importlib.machinery.ModuleSpec(module_name, None)
        module.course_agent = course_agent
        monkeypatch.setitem(sys.modules, module_name, module)
    return calls


def test_a_provider_module_adds_its_agents(fake_provider, tmp_cache):
    assert "selfplay" in agents.available() and "mcts-dagger" in agents.available()
    sp = agents.load("selfplay")
    assert sp.cost.env_steps == 1234 and sp.cost.minutes == 1.5 and sp.max_seeds is None
    assert sp.evaluate(SEEDS).n == len(SEEDS)
    planner = agents.load("mcts-dagger")
    assert planner.cost.simulated_steps == 99
    result = planner.evaluate(SEEDS)
    assert result.seeds == tuple(SEEDS[:3]) and fake_provider == [tuple(SEEDS[:3])]
    planner.evaluate(SEEDS)
    assert len(fake_provider) == 1    # the second call is read from the cache


def test_evaluate_many_gives_what_one_by_one_gives(fake_provider, tmp_cache):
    h, sp, planner = agents.load("heuristic"), agents.load("selfplay"), agents.load("mcts-dagger")
    windy = Perturbation(wind_power=10.0, turbulence_power=1.0)
    jobs = [(h, SEEDS, None), (planner, SEEDS, windy), (h, SEEDS, windy), (sp, SEEDS[:2], None)]
    many = agents.evaluate_many(jobs)
    assert fake_provider == [tuple(SEEDS[:3])]           # the planner's own evaluator, once, in this process
    assert len(list(tmp_cache.glob("eval-*.pt"))) == 4    # every job cached, the workers' ones too
    for r, (agent, seeds, condition) in zip(many, jobs):
        alone = agents.evaluate_agent(agent, seeds, condition, cache=False)
        assert r.name == alone.name and r.seeds == alone.seeds and r.outcomes == alone.outcomes
        np.testing.assert_array_equal(r.returns, alone.returns)
    assert agents.evaluate_many([]) == []


def test_a_missing_provider_is_reported_with_what_is_available(monkeypatch):
    missing = agents.AgentSpec("ghost", "ghost", "99-none", "nothing", provider="lunarlab.no_such_module")
    monkeypatch.setitem(agents.AGENTS, "ghost", missing)
    assert "ghost" not in agents.available()
    with pytest.raises(agents.AgentUnavailable, match="lunarlab.no_such_module.*available now: heuristic"):
        agents.load("ghost")


def test_training_cost_rejects_unknown_fields():
    with pytest.raises(ValueError, match="allowed are"):
        agents.TrainingCost.from_mapping({"env_step": 3})
    assert agents.TrainingCost.from_mapping({"upstream": ["expert"]}).upstream == ("expert",)


def test_seeds_for_respects_max_seeds():
    spec = agents.AGENTS["heuristic"]
    capped = agents.LoadedAgent(spec, heuristic_policy, "x", agents.TrainingCost(), max_seeds=2)
    assert capped.seeds_for(SEEDS) == tuple(SEEDS[:2])
    free = agents.LoadedAgent(spec, heuristic_policy, "x", agents.TrainingCost())
    assert free.seeds_for(SEEDS) == tuple(SEEDS)
    two_caps = agents.LoadedAgent(spec, heuristic_policy, "x", agents.TrainingCost(),
                                  max_seeds={"nominal": 3, "perturbed": 1})
    assert two_caps.seeds_for(SEEDS) == tuple(SEEDS[:3])
    assert two_caps.seeds_for(SEEDS, {"gravity": -10.0}) == tuple(SEEDS[:3])      # the nominal world
    assert two_caps.seeds_for(SEEDS, Perturbation(push=2.0)) == tuple(SEEDS[:1])


# ------------------------------------------------------------ the terminal interface

def test_cli_evaluate_table_and_record(tmp_cache, tmp_path, capsys, monkeypatch):
    from lunarlab.__main__ import main

    monkeypatch.setenv("LUNARLAB_PROGRESS", "0")
    assert main(["evaluate", "heuristic", "--seeds", "dev", "--episodes", "5", "--wind", "10"]) == 0
    out = capsys.readouterr().out
    assert "5 dev seeds" in out and "turbulence_power=1.0" in out and "heuristic:" in out
    assert main(["table", "--agents", "heuristic", "--seeds", "dev", "--episodes", "5"]) == 0
    out = capsys.readouterr().out
    assert "nominal world" in out and "training CPU minutes" in out and "95% CI of the mean" in out
    gif = tmp_path / "h.gif"
    assert main(["record", "heuristic", "--seed", "7", "--out", str(gif)]) == 0
    assert gif.exists() and "return" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["evaluate", "dqn"], "allowed are heuristic, expert"),
    (["record", "pilot", "--seed", "1", "--out", "x.gif"], "allowed are heuristic"),
    (["evaluate", "heuristic", "--seeds", "train"], "invalid choice"),
    (["table", "--condition", "storm"], "invalid choice"),
])
def test_cli_rejects_bad_names_with_the_allowed_ones(argv, message, capsys):
    from lunarlab.__main__ import main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and message in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["evaluate", "heuristic", "--wind", "30"], "wind_power=30.0 is out of range"),
    (["evaluate", "heuristic", "--gravity", "-13"], "gravity=-13.0 is out of range"),
    (["evaluate", "heuristic", "--episodes", "0"], "--episodes must lie in 1..1000"),
    (["evaluate", "heuristic", "--condition", "push 2", "--push", "1"], "not both"),
    (["record", "heuristic", "--seed", "1", "--out", "x.mp4"], ".gif"),
])
def test_cli_reports_bad_values_with_exit_status_2(argv, message, capsys):
    from lunarlab.__main__ import main

    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_chapter_8_figures_draw(tmp_cache):
    import matplotlib

    matplotlib.use("Agg")
    from lunarlab import plots
    from lunarlab.evaluate import compare

    h = agents.load("heuristic")
    a, b = h.evaluate(SEEDS), h.evaluate(SEEDS, {"push": 2.0})
    b = dataclasses_replace(b, name="BC")
    for fig in (plots.agent_bars([a, b], report={"BC": (246.7, 69.3)}), plots.return_strips([a, b]),
                plots.paired_heatmap(["heuristic", "BC"], np.array([[0, 1.0], [-1.0, 0]]),
                                     np.array([[False, True], [True, False]])),
                plots.robustness_sweeps({"push": {"heuristic": [(0.0, a), (2.0, b)]}}),
                plots.experience_panels({"BC": {"environment steps": 10, "expert labels": 10}}, {"BC": 250.0}),
                plots.ci_width_curve([5, 10], {"mean: heuristic": [30, 20], "difference: BC - heuristic": [9, 6]}),
                plots.pipeline(missing=["self-play"])):
        assert fig.axes
        matplotlib.pyplot.close(fig)
    assert compare(a, dataclasses_replace(a, name="x")).mean == 0


def dataclasses_replace(result, **changes):
    import dataclasses

    return dataclasses.replace(result, **changes)
