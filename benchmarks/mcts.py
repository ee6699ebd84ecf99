"""Chapter 7's planner: simulator speed, planner speed, return against the
simulation budget, subtree reuse against rebuilding, all on development seeds.

    OMP_NUM_THREADS=1 python benchmarks/mcts.py                  # 20 development seeds
    OMP_NUM_THREADS=1 python benchmarks/mcts.py --episodes 10 --budgets 0 4 16

Prints, one JSON line each:
* snapshot+restore pairs per second beside the raw step rate (Gymnasium's
  step and the simulator's lean step, in free flight);
* for the weak prior (chapter 7's rule: behavioral cloning from one
  demonstration), with the course's planner (``mcts.PLANNER``: each leaf
  scored by the prior's own learned value, the weak prior's temperature), at
  each budget (0 = the prior alone): mean return, landings, the paired
  difference to the prior, decisions per second (wall time, planning split
  over the cores);
* reuse against rebuild at the same budget, paired on the same seeds.
Everything runs with the evaluation seeds locked; planner runs are cached
artifacts (the chapter reuses those with the same configuration).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import lunarlab  # noqa: F401  (one torch thread)
from lunarlab.dqn import load_expert
from lunarlab.envs import dev_seeds, eval_seeds_locked, make_env
from lunarlab.evaluate import compare, evaluate
from lunarlab.mcts import PLANNER, TEMPERATURE, MCTSConfig, planner_result, prior_value, weak_prior
from lunarlab.simulator import Simulator, restore, snapshot


def simulator_speed(n: int = 20_000) -> dict:
    env = make_env()
    env.reset(seed=1)
    for _ in range(40):
        env.step(2)
    start = time.perf_counter()
    for _ in range(n):
        restore(env, snapshot(env))
    pairs = n / (time.perf_counter() - start)
    snap = snapshot(env)
    rates = {}
    for name, stepper in (("gymnasium step", lambda a: env.step(a)),):
        start = time.perf_counter()
        for i in range(n // 4):
            if i % 20 == 0:
                restore(env, snap)
            stepper(i % 4)
        rates[name] = (n // 4) / (time.perf_counter() - start)
    for label, iterations in (("simulator step, full solver", (180, 60)), ("simulator step, planner's solver",
                                                                           MCTSConfig().solver_iterations)):
        sim = Simulator(1, iterations=iterations)
        start = time.perf_counter()
        for i in range(n // 4):
            if i % 20 == 0:
                sim.restore(snap)
            sim.step(i % 4)
        rates[label] = (n // 4) / (time.perf_counter() - start)
    return {"snapshot+restore pairs/s": round(pairs), **{f"{k} /s": round(v) for k, v in rates.items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20, help="development seeds")
    parser.add_argument("--budgets", type=int, nargs="+", default=[0, 4, 8, 16, 32, 64])
    parser.add_argument("--reuse-budget", type=int, default=16)
    args = parser.parse_args()
    with eval_seeds_locked():
        run(args)


def run(args) -> None:
    print(json.dumps(simulator_speed()), flush=True)
    expert, _ = load_expert(progress=False)
    prior, info = weak_prior(expert)
    print(json.dumps({"weak prior": f"BC from the demonstration on seed {50_005 + info['k']}",
                      "validation mean": round(info["validation_mean"], 1), "tried": info["tried"]}), flush=True)
    seeds = dev_seeds(args.episodes)
    value, value_info = prior_value(prior, PLANNER.gamma)
    print(json.dumps({"prior's value": f"{value_info['states']} states of its own flights",
                      "R2": round(value_info["r2"], 3)}), flush=True)
    planner = dataclasses.replace(PLANNER, prior_temperature=TEMPERATURE["weak prior"])
    base = evaluate(prior, "weak prior", seeds=seeds)
    for budget in args.budgets:
        if budget == 0:
            print(json.dumps({"simulations": 0, **base.row()}), flush=True)
            continue
        r, rec = planner_result(prior, f"MCTS {budget}", seeds, dataclasses.replace(planner, simulations=budget),
                                value=value)
        print(json.dumps({"simulations": budget, **r.row(), "decisions/s": round(rec["decisions"] / rec["seconds"], 1),
                          "simulated steps/decision": round(rec["simulated_steps"] / rec["decisions"], 1),
                          "vs prior": str(compare(r, base))}), flush=True)
    config = dataclasses.replace(planner, simulations=args.reuse_budget)
    reuse, rec_a = planner_result(prior, "reuse", seeds, dataclasses.replace(config, reuse=True), value=value)
    rebuild, rec_b = planner_result(prior, "rebuild", seeds, dataclasses.replace(config, reuse=False), value=value)
    print(json.dumps({"reuse vs rebuild": str(compare(reuse, rebuild)), "reuse": reuse.row(),
                      "rebuild": rebuild.row(),
                      "decisions/s": [round(rec_a["decisions"] / rec_a["seconds"], 1),
                                      round(rec_b["decisions"] / rec_b["seconds"], 1)]}), flush=True)


if __name__ == "__main__":
    main()
