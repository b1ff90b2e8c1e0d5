"""Training throughput of Stable-Baselines3 PPO on highway-env itself, the peer of
`examples/train_ippo.py`.

SB3 has no multi-agent support, so it drives controlled vehicle 0 of the same scenario
(highway-v0, 3 controlled vehicles among 10 IDM vehicles, Kinematics, DiscreteMetaAction;
the other two controlled vehicles keep their initial targets, and every step simulates the
same 13 vehicles). Needs `pip install torch stable-baselines3 highway-env==1.12.1`.

    python bench/sb3_highway_env.py --total-timesteps 512
"""

import argparse
import json
import time

import gymnasium as gym
import highway_env  # noqa: F401  (registers the envs)
from stable_baselines3 import PPO

CONFIG = {"controlled_vehicles": 3, "vehicles_count": 10}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--total-timesteps", type=int, default=512)
    p.add_argument("--n-steps", type=int, default=128)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    env = gym.make("highway-v0", config=CONFIG)
    model = PPO("MlpPolicy", env, n_steps=args.n_steps, batch_size=64, seed=args.seed, verbose=0)
    start = time.perf_counter()
    model.learn(total_timesteps=args.total_timesteps)
    wall = time.perf_counter() - start
    result = {
        "simulator": "highway-env 1.12.1 + SB3 PPO",
        "config": CONFIG,
        "env_steps": args.total_timesteps,
        "wall_s": round(wall, 2),
        "env_steps_per_s": round(args.total_timesteps / wall, 2),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
