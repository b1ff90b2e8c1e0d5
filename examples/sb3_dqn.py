"""Stable-Baselines3 DQN, unchanged, on a batch of jaxhighway envs (one jitted call steps
all of them). Hyperparameters are highway-env's own SB3 DQN example
(scripts/sb3_highway_dqn.py). About 30 s on a 2-core CPU for the default 5,000 steps
(mostly compilation).
Needs `pip install torch stable-baselines3`.

    python examples/sb3_dqn.py --total-timesteps 5000 --num-envs 8
"""

import argparse
import time

import numpy as np
import torch
from stable_baselines3 import DQN
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecMonitor

from jaxhighway.adapters.sb3 import JaxHighwayVecEnv


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env-id", default="highway-fast-v0")
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--total-timesteps", type=int, default=5000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--save", default=None, help="path to save the model (optional)")
    args = p.parse_args()
    # On CPU, torch's intra-op threads and XLA's compete for the cores: with the default
    # thread count SB3 trains ~15x slower here (85 vs 1,350 env-steps/s on 2 cores).
    torch.set_num_threads(1)

    env = VecMonitor(JaxHighwayVecEnv(args.env_id, num_envs=args.num_envs))
    env.seed(args.seed)
    model = DQN(
        "MlpPolicy",
        env,
        policy_kwargs={"net_arch": [256, 256]},
        learning_rate=5e-4,
        buffer_size=15000,
        learning_starts=200,
        batch_size=32,
        gamma=0.8,
        train_freq=1,
        gradient_steps=1,
        target_update_interval=50,
        seed=args.seed,
        verbose=1,
    )
    start = time.perf_counter()
    env.reset()
    env.step(np.ones(args.num_envs, int))  # compile jaxhighway's batched step (~10 s on CPU)
    print(f"compiled in {time.perf_counter() - start:.1f} s")
    start = time.perf_counter()
    model.learn(total_timesteps=args.total_timesteps)
    wall = time.perf_counter() - start
    print(f"{model.num_timesteps} env steps in {wall:.1f} s: {model.num_timesteps / wall:.0f}/s")
    mean, std = evaluate_policy(model, env, n_eval_episodes=16)
    print(f"greedy return over 16 episodes: {mean:.2f} +- {std:.2f}")
    if args.save:
        model.save(args.save)


if __name__ == "__main__":
    main()
