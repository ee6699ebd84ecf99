"""Our Double DQN against Stable-Baselines3's DQN with the RL Zoo's LunarLander settings.

    pip install -e '.[bench]'
    OMP_NUM_THREADS=1 python benchmarks/dqn_vs_sb3.py            # our default budget
    OMP_NUM_THREADS=1 python benchmarks/dqn_vs_sb3.py --steps 100000

Both agents train in this one process, one after the other, on one torch
thread, for the same number of environment steps, and are scored by the same
protocol (``lunarlab.evaluate.evaluate``, greedy) on 100 development seeds,
with the evaluation seeds locked, and paired seed by seed.
SB3 is a benchmark-only dependency: the library and the book never import it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import gymnasium as gym
import torch

import lunarlab  # noqa: F401  (one torch thread)
from lunarlab.dqn import DQNConfig, load_state, make_q_net, train_dqn
from lunarlab.envs import ENV_ID, dev_seeds, eval_seeds_locked
from lunarlab.evaluate import compare, evaluate

# rl-baselines3-zoo, hyperparams/dqn.yml, LunarLander-v2/v3 (n_timesteps 1e5 there)
ZOO_LUNARLANDER = dict(learning_rate=6.3e-4, batch_size=128, buffer_size=50_000, learning_starts=0,
                       gamma=0.99, target_update_interval=250, train_freq=4, gradient_steps=-1,
                       exploration_fraction=0.12, exploration_final_eps=0.1,
                       policy_kwargs=dict(net_arch=[256, 256]))


def train_ours(steps: int, seed: int):
    cfg = dataclasses.replace(DQNConfig(seed=seed), total_steps=steps,
                              eval_start=min(DQNConfig().eval_start, steps))
    t0 = time.perf_counter()
    artifact = train_dqn(cfg, progress=True)
    wall = time.perf_counter() - t0
    return load_state(make_q_net(cfg), artifact["state_dict"]).eval(), wall


def train_sb3(steps: int, seed: int):
    from stable_baselines3 import DQN  # benchmark-only dependency

    env = gym.make(ENV_ID)
    model = DQN("MlpPolicy", env, seed=seed, verbose=0, device="cpu", **ZOO_LUNARLANDER)
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, progress_bar=False)
    wall = time.perf_counter() - t0
    q_net = model.q_net.eval()

    def scores(obs):
        with torch.no_grad():
            return q_net(torch.as_tensor(obs, dtype=torch.float32)).numpy()

    return scores, wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=DQNConfig().total_steps,
                        help="environment steps for both agents")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    with eval_seeds_locked():
        run(args)


def run(args) -> None:
    seeds = dev_seeds(100)
    ours, ours_wall = train_ours(args.steps, args.seed)
    ours_eval = evaluate(ours, "our Double DQN", seeds=seeds)
    sb3, sb3_wall = train_sb3(args.steps, args.seed)
    sb3_eval = evaluate(sb3, "SB3 DQN (RL Zoo settings)", seeds=seeds)

    rows = []
    for res, wall in ((ours_eval, ours_wall), (sb3_eval, sb3_wall)):
        rows.append(dict(agent=res.name, env_steps=args.steps, wall_s=round(wall, 1), mean=round(res.mean, 1),
                         std=round(res.std, 1), landed=res.landed, crashed=res.crashed, hovered=res.hovered))
        print(json.dumps(rows[-1]))
    print(f"\nreturn: ours {ours_eval.mean:.1f} +/- {ours_eval.std:.1f}, "
          f"SB3 {sb3_eval.mean:.1f} +/- {sb3_eval.std:.1f} (spread)")
    print(f"paired: {compare(ours_eval, sb3_eval)}")
    print(f"wall-clock: ours {ours_wall:.0f} s, SB3 {sb3_wall:.0f} s, SB3/ours = {sb3_wall / ours_wall:.2f}")


if __name__ == "__main__":
    main()
