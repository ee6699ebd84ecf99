"""Self-play over training seeds, and the ablations (one component off at a time).

    OMP_NUM_THREADS=1 python benchmarks/selfplay.py                         # training seeds 0 1 2
    OMP_NUM_THREADS=1 python benchmarks/selfplay.py --seeds 0 --ablations   # + every ablation row, seed 0
    OMP_NUM_THREADS=1 python benchmarks/selfplay.py --seeds 0 --ablations "kl and gate" "td loss"
    OMP_NUM_THREADS=1 python benchmarks/selfplay.py --seeds 0 --base no-gate --ablations   # rows without the gate
    OMP_NUM_THREADS=1 python benchmarks/selfplay.py --seeds 0 --set reset_on_reject=False   # any field changed

Every agent starts from chapter 5's DAgger student and is scored on development
seeds (``DEV_SEEDS``, 100 by default) under every condition of the robustness
suite and under nominal physics, with the evaluation seeds locked. Per row:
the suite's mean paired difference to the start and to the expert (with the
bootstrap 95% CI), failures (crashed + hovered) summed over the suite, the
nominal difference to the start and the nominal failures, the training
minutes, how many candidates the gate accepted (and each one's share of gate
seeds won), where the candidates in the league lose their points on the gate's
nearly tied pairs (chapter 6: the return and the main engine's fuel, candidate
minus start, and how many steps later a leg first touches), and whether the
issue's bar holds:

* suite: >= +20 against both the start and the expert with the CI above 0,
  and at most half the expert's failures;
* nominal: mean >= the start's - 3, failures <= the start's + 1.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json

import lunarlab  # noqa: F401  (one torch thread)
from lunarlab import agents, gate
from lunarlab.dqn import load_expert
from lunarlab.envs import dev_seeds, eval_seeds_locked
from lunarlab.evaluate import compare, evaluate, evaluate_suite
from lunarlab.selfplay import ABLATIONS, SelfPlayConfig, load_selfplays
from lunarlab.verdicts import robustness_bar


def bar_row(name: str, agent, refs: dict, seeds, history: dict, league: list) -> dict:
    """Score ``agent`` and compare it with the start and the expert, seed by seed."""
    minutes = history["cpu_seconds"] / 60
    suite = evaluate_suite(agent, name, seeds)
    nominal = evaluate(agent, name, seeds)
    vs_start, vs_expert = compare(suite, refs["start suite"]), compare(suite, refs["expert suite"])
    nominal_vs_start = compare(nominal, refs["start nominal"])
    fails = sum(r.failures for r in suite.values())
    expert_fails = sum(r.failures for r in refs["expert suite"].values())
    met = robustness_bar(suite, nominal, refs["start suite"], refs["start nominal"], refs["expert suite"])["met"]
    over_suite = met.index.str.startswith("suite")
    suite_ok, nominal_ok = bool(met[over_suite].all()), bool(met[~over_suite].all())
    return {"agent": name, "suite vs start": round(vs_start.mean, 1),
            "ci": [round(x, 1) for x in vs_start.ci], "suite vs expert": round(vs_expert.mean, 1),
            "ci expert": [round(x, 1) for x in vs_expert.ci], "suite failures": fails,
            "expert suite failures": expert_fails, "nominal vs start": round(nominal_vs_start.mean, 1),
            "nominal failures": nominal.failures, "start nominal failures": refs["start nominal"].failures,
            "suite mean": round(sum(r.mean for r in suite.values()) / len(suite), 1),
            "minutes": round(minutes, 2), "accepted": int(sum(history["accepted"][1:])),
            "gate shares": [round(x, 2) for x in history["gate_share"][1:]],
            **near_ties(league),
            "suite bar": suite_ok, "nominal bar": nominal_ok}


def near_ties(league: list) -> dict:
    """The league's candidates against its first member (the start) on the gate's nearly tied pairs."""
    if len(league) < 2:
        return {"near ties": "no candidate joined"}
    pooled = gate.near_tie_costs(gate.gate_flights(league[0], league[1:])).loc["all candidates"]
    return {"near ties: return": round(pooled["return"], 2), "main engine": round(pooled["main engine"], 2),
            "touchdown steps later": round(pooled["touchdown step"], 1)}


def changed_fields(assignments: list[str]) -> dict:
    """``["reset_on_reject=False", "safety_cost=0.0"]`` -> ``{"reset_on_reject": False, "safety_cost": 0.0}``."""
    fields = {f.name for f in dataclasses.fields(SelfPlayConfig)}
    out = {}
    for a in assignments:
        name, sep, value = a.partition("=")
        if not sep or name not in fields:
            raise SystemExit(f"--set takes FIELD=VALUE with FIELD one of SelfPlayConfig's fields, got {a!r}")
        try:
            out[name] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            raise SystemExit(f"--set {name}: {value!r} is not a Python literal (e.g. False, 0.0, 3)") from None
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="self-play training seeds")
    parser.add_argument("--ablations", nargs="*", default=None,
                        help=f"components to switch off, one row each (none given: all of {list(ABLATIONS)})")
    parser.add_argument("--episodes", type=int, default=100, help="development seeds per condition")
    parser.add_argument("--base", choices=("issue", "no-gate"), default="issue",
                        help="the recipe the rows start from: the issue's (gated), or the same without the gate "
                             "(with the gate on, a row whose candidates are all refused is the start again)")
    parser.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                        help="change fields of the base recipe, e.g. reset_on_reject=False safety_cost=0.0 "
                             "(values are Python literals; SelfPlayConfig checks them)")
    args = parser.parse_args()
    with eval_seeds_locked():
        run(args)


def run(args) -> None:
    expert, _ = load_expert(progress=False)
    start = agents.load("dagger", progress=False).policy      # chapter 5's student
    seeds = dev_seeds(args.episodes)
    refs = {"start suite": evaluate_suite(start, "DAgger", seeds), "start nominal": evaluate(start, "DAgger", seeds),
            "expert suite": evaluate_suite(expert, "expert", seeds)}
    for name in ("start", "expert"):
        suite = refs[f"{name} suite"]
        print(json.dumps({"agent": name, "suite mean": round(sum(r.mean for r in suite.values()) / len(suite), 1),
                          "suite failures": sum(r.failures for r in suite.values()),
                          "per condition": {c: round(r.mean, 1) for c, r in suite.items()}}), flush=True)
    base = SelfPlayConfig() if args.base == "issue" else SelfPlayConfig().without("gate")
    label = "self-play" if args.base == "issue" else "self-play without gate"
    if args.set:
        base = dataclasses.replace(base, **changed_fields(args.set))
        label += f" ({', '.join(args.set)})"
    runs = {f"{label} seed {seed}": dataclasses.replace(base, seed=seed) for seed in args.seeds}
    if args.ablations is not None:
        runs |= {f"{label}, no {component} (seed {args.seeds[0]})":
                 dataclasses.replace(base.without(component), seed=args.seeds[0])
                 for component in args.ablations or list(ABLATIONS)}
    for row, (agent, history, league) in load_selfplays(start, expert, runs).items():   # two at a time
        print(json.dumps(bar_row(row, agent, refs, seeds, history, league)), flush=True)


if __name__ == "__main__":
    main()
