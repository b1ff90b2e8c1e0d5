"""Stable-Baselines3 on jaxhighway vs SB3 on highway-env 1.12.1, in one run.

Same scenario (highway-fast-v0 defaults unless `--env-id`), same SB3 DQN (highway-env's
own example hyperparameters), same number of envs: highway-env through SB3's
`DummyVecEnv` of `gym.make` envs, jaxhighway through `JaxHighwayVecEnv` (one jitted,
vmapped step, compiled before timing). Reports the median over `--repeats` of
(1) env-steps/s of `DQN.learn` and (2) env-steps/s of the VecEnv alone under random
actions. Needs torch, stable-baselines3 and highway-env==1.12.1.

    python bench/sb3_jaxhighway.py --total-timesteps 2000 --num-envs 8 --repeats 3
"""

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import gymnasium as gym
import highway_env  # noqa: F401  (registers the envs)
import jax
import numpy as np
import stable_baselines3
import torch
from stable_baselines3 import DQN
from stable_baselines3.common.vec_env import DummyVecEnv

from jaxhighway.adapters.sb3 import JaxHighwayVecEnv

DQN_KWARGS = dict(
    policy_kwargs={"net_arch": [256, 256]}, learning_rate=5e-4, buffer_size=15000,
    learning_starts=200, batch_size=32, gamma=0.8, train_freq=1, gradient_steps=1,
    target_update_interval=50, verbose=0, device="cpu",
)  # fmt: skip


def make_venv(sim: str, env_id: str, n: int):
    if sim == "highway-env":
        return DummyVecEnv([lambda: gym.make(env_id) for _ in range(n)])
    return JaxHighwayVecEnv(env_id, num_envs=n)


def random_steps_per_s(venv, steps: int) -> float:
    rng = np.random.default_rng(0)
    venv.seed(0)
    venv.reset()
    n = venv.num_envs
    start = time.perf_counter()
    for _ in range(steps // n):
        venv.step(rng.integers(0, 5, n))
    return (steps // n) * n / (time.perf_counter() - start)


def dqn_steps_per_s(venv, steps: int, seed: int) -> float:
    model = DQN("MlpPolicy", venv, seed=seed, **DQN_KWARGS)
    start = time.perf_counter()
    model.learn(total_timesteps=steps)
    return model.num_timesteps / (time.perf_counter() - start)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env-id", default="highway-fast-v0")
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--total-timesteps", type=int, default=2000)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", default="bench/results/sb3")
    args = p.parse_args()
    torch.set_num_threads(1)
    results = {}
    for sim in ("highway-env", "jaxhighway"):
        venv = make_venv(sim, args.env_id, args.num_envs)
        random_steps_per_s(venv, 2 * args.num_envs)  # warm-up (jaxhighway: compile)
        rand = [random_steps_per_s(venv, args.total_timesteps) for _ in range(args.repeats)]
        learn = [dqn_steps_per_s(venv, args.total_timesteps, s) for s in range(args.repeats)]
        results[sim] = {
            "dqn_learn_env_steps_per_s": round(statistics.median(learn), 1),
            "random_env_steps_per_s": round(statistics.median(rand), 1),
            "dqn_runs": [round(x, 1) for x in learn],
            "random_runs": [round(x, 1) for x in rand],
        }
        print(sim, json.dumps(results[sim]), flush=True)
    out = {
        "env_id": args.env_id,
        "num_envs": args.num_envs,
        "env_steps_per_run": args.total_timesteps,
        "repeats": args.repeats,
        "dqn": DQN_KWARGS,
        "hardware": f"{platform.processor() or platform.machine()}, jax {jax.default_backend()}, "
        f"torch {torch.__version__} (1 thread), SB3 {stable_baselines3.__version__}",
        "results": results,
        "speedup_dqn_learn": round(
            results["jaxhighway"]["dqn_learn_env_steps_per_s"]
            / results["highway-env"]["dqn_learn_env_steps_per_s"], 2,
        ),
        "speedup_random": round(
            results["jaxhighway"]["random_env_steps_per_s"]
            / results["highway-env"]["random_env_steps_per_s"], 2,
        ),
    }  # fmt: skip
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(f"{args.out}.json").write_text(json.dumps(out, indent=2) + "\n")
    rows = [
        f"| {sim} | {r['dqn_learn_env_steps_per_s']} | {r['random_env_steps_per_s']} |"
        for sim, r in results.items()
    ]
    md = "\n".join([
        f"# SB3 on jaxhighway vs highway-env ({args.env_id}, {args.num_envs} envs)",
        "",
        f"Median of {args.repeats} runs of {args.total_timesteps} env steps; {out['hardware']}.",
        "Produced by `python bench/sb3_jaxhighway.py`.",
        "",
        "| simulator | SB3 DQN learn env-steps/s | VecEnv random-action env-steps/s |",
        "|---|---|---|",
        *rows,
        "",
        f"Speed-up: DQN learn x{out['speedup_dqn_learn']}, env alone x{out['speedup_random']}.",
        "",
    ])  # fmt: skip
    Path(f"{args.out}.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
