"""How much room the robustness suite leaves: the expert's lost flights that a change of actions saves.

    OMP_NUM_THREADS=1 python benchmarks/rescue.py                  # 100 dev seeds, the chapter's table, then the search
    OMP_NUM_THREADS=1 python benchmarks/rescue.py --population 512 --rounds 6
    OMP_NUM_THREADS=1 python benchmarks/rescue.py --planner 16 64 --margin 0   # instead: does search save them?

First the table of chapter 6 (:func:`lunarlab.rescue.rescue_table`, cached):
each flight the expert loses on development seeds under a suite condition,
replayed with one window of changed actions. Then a wider search for the
flights no window saved: a cross-entropy search over whole sequences of the
first ``--horizon`` actions (open loop; the expert flies on after them).
Each round draws ``--population`` sequences from per-step action
probabilities (the first round uniform, plus the expert's own opening), keeps
the best tenth by return and moves the probabilities toward them. A flight is
saved when one sequence lands. Prints one JSON line per condition and one for
the suite: lost flights, saved by one window, saved by the search, neither.

Run with its defaults on 20 December (11.4 minutes on one core for the
search): of the expert's 135 lost flights, one window saved 82 and the search
7 of the other 53 (3 in wind 15, 1 pushed by 2, 3 pushed by 3). The 46 that
neither saved were all pushed (15 by 2, 31 by 3) and lost at a median of 47.5
steps, under a second after the shove. Every loss in wind or changed gravity
was saved by one or the other.

``--planner`` asks instead whether search saves them: chapter 7's planner
with the DAgger prior (``mcts.PLANNERS["DAgger"]``, at each simulation budget
given, ``--margin`` its override margin) flies the same development seeds
under each condition of the suite, in a copy of the world that knows the
wind's course and the shove (its own engine noise, and a cheaper solver in
free flight). One JSON line per condition and one for the
suite: the failures (crashed + hovered) of the expert and of DAgger flown
alone, and of each planner; the suite's line adds chapter 6's bar (at most
half the expert's failures) and the planners' minutes (wall, two cores).

Run on 22 December with ``--planner`` (the course's planner: 16 simulations,
margin 2; 7.9 minutes): of the 600 flights the expert lost 135, DAgger 110 and
the planner 109 (9, 22, 5, 0, 26 and 47 in the suite's order; DAgger 12, 23,
5, 0, 24, 46), against at most 67 for the bar. Letting search override the
prior freely did worse: with ``--margin 0``, under push 3, push 2 and wind 10
alone (of the suite; 35 minutes), the planner lost 106 flights at 16
simulations and 114 at 64, where DAgger and the course's planner lost 82.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np

import lunarlab  # noqa: F401  (one torch thread)
from lunarlab import agents, mcts, rescue
from lunarlab.envs import N_ACTIONS, ROBUSTNESS_SUITE, dev_seeds, eval_seeds_locked
from lunarlab.evaluate import evaluate
from lunarlab.progress import progress_bar
from lunarlab.rollout import run_episode


def sequence_search(pilot, seed: int, condition, horizon: int, population: int, rounds: int,
                    rng: np.random.Generator) -> dict:
    """Cross-entropy search over the first ``horizon`` actions of one flight (then ``pilot``)."""
    own = run_episode(pilot, seed, perturbation=condition)
    probs = np.full((horizon, N_ACTIONS), 1.0 / N_ACTIONS)
    best = own.ret
    for r in range(rounds):
        seqs = np.stack([[rng.choice(N_ACTIONS, p=p) for p in probs] for _ in range(population)])
        if r == 0:
            seqs[0] = np.resize(own.actions[:horizon], horizon)
        returns = np.empty(population)
        for i, seq in enumerate(seqs):
            episode = run_episode(rescue.with_actions(pilot, 0, seq), seed, perturbation=condition)
            if episode.outcome == "landed":
                return {"saved": True, "round": r + 1, "best return": episode.ret}
            returns[i] = episode.ret
        best = max(best, returns.max())
        elite = seqs[np.argsort(returns)[-max(population // 10, 1):]]
        counts = np.stack([np.bincount(elite[:, t], minlength=N_ACTIONS) for t in range(horizon)])
        probs = 0.7 * counts / len(elite) + 0.3 * probs
    return {"saved": False, "round": rounds, "best return": float(best)}


def planner_rows(expert, dagger, seeds, budgets: list[int], margin: float | None,
                 suite=ROBUSTNESS_SUITE) -> list[dict]:
    """The expert, DAgger and chapter 7's planner with DAgger's prior (at each budget) under each
    condition of ``suite``, on the same seeds: a line of failures per condition, then the suite's
    (each printed as it comes, and returned)."""
    course = mcts.PLANNERS["DAgger"]
    margin = course.override_margin if margin is None else margin
    configs = {f"planner, {b} simulations": dataclasses.replace(course, simulations=b, override_margin=margin)
               for b in budgets or [course.simulations]}
    value, _ = mcts.prior_value(dagger, course.gamma)
    lines, minutes = [], dict.fromkeys(configs, 0.0)
    for name, condition in suite.items():
        line = {"condition": name, "expert": evaluate(expert, "expert", seeds, condition).failures,
                "DAgger": evaluate(dagger, "DAgger", seeds, condition).failures}
        for label, config in configs.items():
            result, record = mcts.planner_result(dagger, label, seeds, config, condition, value=value)
            line[label] = result.failures
            minutes[label] += record["seconds"] / 60
        lines.append(line)
        print(json.dumps(line), flush=True)
    total = {k: sum(line[k] for line in lines) for k in lines[0] if k != "condition"}
    lines.append({"condition": "suite", **total, "bar: at most": total["expert"] // 2, "dev seeds": len(seeds),
                  "override margin": margin,
                  "minutes (wall, cached after the first run)": {k: round(v, 1) for k, v in minutes.items()}})
    print(json.dumps(lines[-1]), flush=True)
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=100, help="development seeds (default 100, as chapter 6)")
    parser.add_argument("--tries", type=int, default=64, help="windows per lost flight (default 64, as chapter 6)")
    parser.add_argument("--horizon", type=int, default=60, help="actions searched from the start (default 60)")
    parser.add_argument("--population", type=int, default=256, help="sequences per round (default 256)")
    parser.add_argument("--rounds", type=int, default=4, help="rounds of the search (default 4)")
    parser.add_argument("--planner", type=int, nargs="*", metavar="SIMS",
                        help="instead: chapter 7's DAgger planner at these simulation budgets (none: its own)")
    parser.add_argument("--margin", type=float, help="with --planner: its override margin (default: the course's)")
    args = parser.parse_args()
    if args.margin is not None and args.planner is None:
        raise SystemExit("--margin is the planner's: give it with --planner")
    if args.planner is not None:
        if any(b < 1 for b in args.planner):
            raise SystemExit(f"--planner takes simulation budgets >= 1, got {args.planner}")
        with eval_seeds_locked():
            planner_rows(agents.load("expert").policy, agents.load("dagger").policy, dev_seeds(args.seeds),
                         args.planner, args.margin)
        return

    with eval_seeds_locked():
        expert = agents.load("expert").policy
        t0 = time.perf_counter()
        table = rescue.rescue_table(expert, dev_seeds(args.seeds), ROBUSTNESS_SUITE, tries=args.tries)
        window_minutes = (time.perf_counter() - t0) / 60
        rng = np.random.default_rng(0)
        searched = table[~table["saved"]]
        found = {}
        t0 = time.perf_counter()
        for row in progress_bar(list(searched.itertuples()), desc="sequence search", unit="flight"):
            found[(row.condition, row.seed)] = sequence_search(
                expert, row.seed, ROBUSTNESS_SUITE[row.condition], args.horizon, args.population, args.rounds, rng)
        search_minutes = (time.perf_counter() - t0) / 60

    table["saved by search"] = [found.get((c, s), {"saved": False})["saved"]
                                for c, s in zip(table["condition"], table["seed"])]
    for name in [*ROBUSTNESS_SUITE, "suite"]:
        rows = table if name == "suite" else table[table["condition"] == name]
        line = {"condition": name, "lost": len(rows), "saved by one window": int(rows["saved"].sum()),
                "saved by the search": int(rows["saved by search"].sum()),
                "neither": int((~rows["saved"] & ~rows["saved by search"]).sum()),
                "median step lost, neither": (float(rows.loc[~rows["saved"] & ~rows["saved by search"], "steps"]
                                                    .median()) if len(rows) else None)}
        if name == "suite":
            line.update({"dev seeds": args.seeds, "windows per flight": args.tries,
                         "search": f"{args.rounds} rounds x {args.population} sequences of {args.horizon} actions",
                         "minutes (windows, cached after the first run)": round(window_minutes, 1),
                         "minutes (search)": round(search_minutes, 1)})
        print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main()
