"""Train the DQN expert for several training seeds and score each on development seeds.

    OMP_NUM_THREADS=1 python benchmarks/dqn_expert.py                # seeds 0 1 2
    OMP_NUM_THREADS=1 python benchmarks/dqn_expert.py --seeds 0 --refresh
    OMP_NUM_THREADS=1 python benchmarks/dqn_expert.py --seeds 0 --ablations   # one change at a time
    OMP_NUM_THREADS=1 python benchmarks/dqn_expert.py --held-out     # also the held-out result

Every figure a choice is made from (the bar, the ablations) is measured on
``DEV_SEEDS`` with the evaluation seeds locked; each ablation is also paired,
seed by seed, against the default recipe of the same training seed. Only
``--held-out`` touches the evaluation seeds, after all choices, in lines that
say "held-out result".

Each seed goes through the artifact cache (``load_expert``), so the chapter,
which uses seed 0, finds its expert trained. The CPU seconds are the ones
measured while training (stored in the history); ``--refresh`` retrains.
The bar: mean >= 250, mean - std >= 200, >= 95 % landed, <= 2 % hovered,
<= 600 CPU seconds of training on one thread.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import lunarlab  # noqa: F401  (one torch thread)
from lunarlab.dqn import DQNConfig, load_expert
from lunarlab.envs import DEV_SEEDS, dev_seeds, eval_seeds_locked
from lunarlab.evaluate import compare, evaluate


# Each ablation changes one design choice of the default recipe.
ABLATIONS = {
    "default recipe": {},
    "Huber loss": {"loss": "huber"},
    "800k steps": {"total_steps": 800_000},
    "1-step returns": {"n_step": 1},
    "vanilla DQN target": {"double": False},
    "time-limit cut is terminal": {"truncation_is_terminal": True},
    "keep the last checkpoint": {"select_by": "last"},
    "early stopping (patience 4)": {"patience": 4},
    "constant learning rate": {"lr_schedule": "constant"},
}


def score(seed: int, name: str, override: dict, seeds, refresh: bool = False, progress: bool = True,
          base: DQNConfig | None = None):
    """Train (or load) one expert and score it on ``seeds``: (row, EvalResult)."""
    cfg = dataclasses.replace(base or DQNConfig(seed=seed), seed=seed, **override)
    net, history = load_expert(cfg, refresh=refresh, progress=progress)
    result = evaluate(net, f"DQN seed {seed}, {name}", seeds=seeds)
    row = dict(seed=seed, variant=name, env_steps=history["env_steps"], cpu_s=round(history["cpu_seconds"], 1),
               mean=round(result.mean, 1), std=round(result.std, 1),
               mean_minus_std=round(result.mean - result.std, 1),
               landed_pct=100 * result.landed / result.n, crashed_pct=100 * result.crashed / result.n,
               hovered_pct=100 * result.hovered / result.n, best_step=history["best_step"])
    row["bar"] = (row["mean"] >= 250 and row["mean_minus_std"] >= 200 and row["landed_pct"] >= 95
                  and row["hovered_pct"] <= 2 and row["cpu_s"] <= 600)
    return row, result


def ablation_rows(seeds: list[int], episodes: int = 100, names=None, override: dict | None = None,
                  base: DQNConfig | None = None, refresh: bool = False, progress: bool = True) -> list[dict]:
    """Every ablation for every training seed, scored on development seeds only (the
    evaluation seeds are locked while this runs), each paired against the default
    recipe of the same training seed."""
    dev = dev_seeds(episodes)
    rows = []
    with eval_seeds_locked():
        for seed in seeds:
            default = None
            for name, change in ABLATIONS.items():
                if names is not None and name not in names and name != "default recipe":
                    continue
                row, result = score(seed, name, {**(override or {}), **change}, dev, refresh, progress, base)
                if default is None:
                    default = result
                else:
                    paired = compare(result, default)
                    row.update(vs_default=round(paired.mean, 1), vs_default_ci=[round(x, 1) for x in paired.ci])
                rows.append(row)
                print(json.dumps(row), flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--refresh", action="store_true", help="retrain even if cached")
    parser.add_argument("--override", type=json.loads, default={},
                        help='JSON of DQNConfig fields to change, e.g. \'{"n_step": 1}\'')
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--episodes", type=int, default=100, help="development seeds per score")
    parser.add_argument("--ablations", action="store_true",
                        help="for each seed, also train every variant in ABLATIONS (development seeds only)")
    parser.add_argument("--only", nargs="+", choices=list(ABLATIONS), metavar="NAME",
                        help=f"with --ablations, only these variants (and the default): {list(ABLATIONS)}")
    parser.add_argument("--held-out", action="store_true",
                        help="also score the recipe on the held-out evaluation seeds, printed as 'held-out result'")
    args = parser.parse_args()
    if args.ablations and args.held_out:
        parser.error("ablations are scored on development seeds only; --held-out is for the recipe alone")

    if args.ablations:
        rows = ablation_rows(args.seeds, args.episodes, names=args.only, override=args.override,
                             refresh=args.refresh, progress=not args.quiet)
    else:
        rows = []
        with eval_seeds_locked():
            for seed in args.seeds:
                row, _ = score(seed, "recipe", args.override, dev_seeds(args.episodes), args.refresh, not args.quiet)
                rows.append(row)
                print(json.dumps(row), flush=True)

    print(f"\non {args.episodes} development seeds ({DEV_SEEDS[0]} on); vs default: paired mean difference [95% CI]")
    print("seed  variant                     env_steps   cpu_s   mean    std  mean-std"
          "  landed%  crashed%  hovered%  bar  vs default")
    for r in rows:
        paired = (f"{r['vs_default']:+.1f} [{r['vs_default_ci'][0]:+.1f}, {r['vs_default_ci'][1]:+.1f}]"
                  if "vs_default" in r else "")
        print(f"{r['seed']:>4}  {r['variant']:<26}  {r['env_steps']:>9}  {r['cpu_s']:>6.0f}  {r['mean']:>5.1f}"
              f"  {r['std']:>5.1f}  {r['mean_minus_std']:>8.1f}  {r['landed_pct']:>7.0f}  {r['crashed_pct']:>8.0f}"
              f"  {r['hovered_pct']:>8.0f}  {'yes' if r['bar'] else 'NO ':3}  {paired}")

    if args.held_out:
        for seed in args.seeds:
            net, _ = load_expert(dataclasses.replace(DQNConfig(seed=seed), **args.override), progress=False)
            print(f"held-out result: {evaluate(net, f'DQN seed {seed}')}")


if __name__ == "__main__":
    main()
