"""DAgger students over several torch seeds, with and without random actions in the rollouts.

    OMP_NUM_THREADS=1 python benchmarks/dagger_students.py                       # seeds 0-5, noise 0 and 0.2
    OMP_NUM_THREADS=1 python benchmarks/dagger_students.py --seeds 0 1 --noise 0.2 --bc

Every student has chapter 5's configuration (20 demonstrations, 5 rounds of
10 labelled student episodes), its own torch seed, and learns from the seed-0
expert. Each is scored on development seeds (``DEV_SEEDS``, 300 by default)
with the evaluation seeds locked, so that choices made from this table do not
leak into the book's numbers. What separates the
recipes is the failed flights (crashes plus hovers to the time limit): one
among a hundred flights is enough to double a student's standard deviation.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import lunarlab  # noqa: F401  (one torch thread)
from lunarlab.dqn import load_expert
from lunarlab.envs import dev_seeds, eval_seeds_locked
from lunarlab.evaluate import evaluate
from lunarlab.imitation import ImitationConfig, train_student


def score_seeds(episodes: int) -> list[int]:
    """The development seeds every student is scored on."""
    return dev_seeds(episodes)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5], help="student torch seeds")
    parser.add_argument("--noise", type=float, nargs="+", default=[0.0, 0.2],
                        help="shares of rollout steps flown with a random action")
    parser.add_argument("--bc", action="store_true", help="also score the behavioral-cloning students")
    parser.add_argument("--episodes", type=int, default=300, help="development seeds per student")
    args = parser.parse_args()

    with eval_seeds_locked():
        run(args)


def run(args) -> None:
    expert, _ = load_expert(progress=False)
    dev = score_seeds(args.episodes)
    print(json.dumps(evaluate(expert, "expert", seeds=dev).row()), flush=True)
    recipes = [("BC", "BC", ImitationConfig(demo_episodes=20, dagger_iterations=0))] if args.bc else []
    recipes += [("DAgger", f"DAgger, rollout noise {noise}",
                 ImitationConfig(demo_episodes=20, dagger_iterations=5, dagger_episodes=10, rollout_noise=noise))
                for noise in args.noise]
    failures = {}
    for method, name, config in recipes:
        for seed in args.seeds:
            student, _ = train_student(method, expert, dataclasses.replace(config, seed=seed))
            r = evaluate(student, f"{name}, seed {seed}", seeds=dev)
            failures.setdefault(name, []).append(r.crashed + r.hovered)
            print(json.dumps({**r.row(), "failed": failures[name][-1]}), flush=True)
    print(f"\nfailed flights out of {args.episodes} development seeds, for student seeds {args.seeds}:")
    for name, f in failures.items():
        print(f"  {name:28s} {f}  total {sum(f)} ({100 * sum(f) / (len(f) * args.episodes):.2f}%), "
              f"students without a failure {sum(x == 0 for x in f)}/{len(f)}")


if __name__ == "__main__":
    main()
