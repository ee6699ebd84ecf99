"""Train the DQN expert for several training seeds and score each on the held-out seeds.

    OMP_NUM_THREADS=1 python benchmarks/dqn_expert.py                # seeds 0 1 2
    OMP_NUM_THREADS=1 python benchmarks/dqn_expert.py --seeds 0 --refresh
    OMP_NUM_THREADS=1 python benchmarks/dqn_expert.py --seeds 0 --ablations   # one change at a time

Each seed goes through the artifact cache (``load_expert``), so the chapter,
which uses seed 0, finds its expert trained. The wall-clock figure is the one
measured while training (stored in the history); ``--refresh`` retrains.
The bar: mean >= 250, mean - std >= 200, >= 95 % landed, <= 2 % hovered,
<= 600 s of training on one thread.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import lunarlab  # noqa: F401  (one torch thread)
from lunarlab.dqn import DQNConfig, load_expert
from lunarlab.evaluate import evaluate


# Each ablation changes one design choice of the default recipe.
ABLATIONS = {
    "default recipe": {},
    "Huber loss": {"loss": "huber"},
    "800k steps": {"total_steps": 800_000},
    "1-step returns": {"n_step": 1},
    "vanilla DQN target": {"double": False},
    "time-limit cut is terminal": {"truncation_is_terminal": True},
    "keep the last checkpoint": {"select_by": "last"},
    "constant learning rate": {"lr_schedule": "constant"},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--refresh", action="store_true", help="retrain even if cached")
    parser.add_argument("--override", type=json.loads, default={},
                        help='JSON of DQNConfig fields to change, e.g. \'{"n_step": 1}\'')
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--ablations", action="store_true",
                        help="for each seed, also train every variant in ABLATIONS")
    args = parser.parse_args()

    runs = [(seed, name, {**args.override, **change}) for seed in args.seeds
            for name, change in (ABLATIONS.items() if args.ablations else [("recipe", {})])]
    rows = []
    for seed, name, override in runs:
        cfg = dataclasses.replace(DQNConfig(seed=seed), **override)
        net, history = load_expert(cfg, refresh=args.refresh, progress=not args.quiet)
        result = evaluate(net, f"DQN seed {seed}")
        row = dict(seed=seed, variant=name, env_steps=history["env_steps"], wall_s=round(history["wall_seconds"], 1),
                   mean=round(result.mean, 1), std=round(result.std, 1),
                   mean_minus_std=round(result.mean - result.std, 1),
                   landed_pct=100 * result.landed / result.n, crashed_pct=100 * result.crashed / result.n,
                   hovered_pct=100 * result.hovered / result.n, best_step=history["best_step"])
        row["bar"] = (row["mean"] >= 250 and row["mean_minus_std"] >= 200 and row["landed_pct"] >= 95
                      and row["hovered_pct"] <= 2 and row["wall_s"] <= 600)
        rows.append(row)
        print(json.dumps(row), flush=True)

    print("\nseed  variant                     env_steps  wall_s   mean    std  mean-std"
          "  landed%  crashed%  hovered%  bar")
    for r in rows:
        print(f"{r['seed']:>4}  {r['variant']:<26}  {r['env_steps']:>9}  {r['wall_s']:>6.0f}  {r['mean']:>5.1f}  {r['std']:>5.1f}"
              f"  {r['mean_minus_std']:>8.1f}  {r['landed_pct']:>7.0f}  {r['crashed_pct']:>8.0f}"
              f"  {r['hovered_pct']:>8.0f}  {'yes' if r['bar'] else 'NO'}")


if __name__ == "__main__":
    main()
