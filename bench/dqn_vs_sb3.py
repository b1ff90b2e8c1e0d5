"""jaxhighway DQN vs Stable-Baselines3 DQN on highway-env, same config, same env steps.

Both train highway-env's documented DQN recipe on highway-fast-v0 (one controlled vehicle,
20 IDM vehicles; highway-env's `scripts/sb3_highway_dqn.py`: MLP [256, 256], lr 5e-4,
buffer 15,000, learning_starts 200, batch 32, gamma 0.8, one gradient step per env step,
hard target update every 50 steps, epsilon 1 -> 0.05 over the first 10% of training; plain
DQN targets, as SB3's) for `--total-timesteps` env steps:

- SB3 `DQN("MlpPolicy", gym.make("highway-fast-v0"))`, the env stepping in Python;
- `algos.dqn` with the same hyperparameters and `num_envs=1` (so one env step per gradient
  step, as SB3), the whole loop in `jit`; compile time reported separately.

Then both greedy policies drive highway-env itself on the same `--eval-episodes` seeds
(plus the random and idle baselines), so the final returns compare like for like. Needs
`pip install torch==2.13.0 stable-baselines3` beside the test extra.

    python bench/dqn_vs_sb3.py --total-timesteps 20000
"""

import argparse
import dataclasses
import json
import platform
import sys
import time
from pathlib import Path

import jax
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "examples"))
import jaxhighway  # noqa: E402
from algos import dqn, evaluation  # noqa: E402

RECIPE = dict(
    lr=5e-4, buffer_size=15_000, learning_starts=200, batch_size=32, gamma=0.8,
    gradient_steps=1, target_update_interval=50, exploration_fraction=0.1,
    exploration_initial_eps=1.0, exploration_final_eps=0.05, max_grad_norm=10.0,
    hidden_sizes=(256, 256),
)  # fmt: skip


def run_sb3(total_timesteps: int, seed: int) -> tuple[dict, object]:
    import gymnasium as gym
    import highway_env  # noqa: F401
    import torch
    from stable_baselines3 import DQN

    # One torch thread: faster for this small MLP on 2 cores, and XLA's threads (idle by
    # now) cannot contend with it.
    torch.set_num_threads(1)
    env = gym.make("highway-fast-v0")
    model = DQN(
        "MlpPolicy", env, policy_kwargs=dict(net_arch=list(RECIPE["hidden_sizes"])),
        learning_rate=RECIPE["lr"], buffer_size=RECIPE["buffer_size"],
        learning_starts=RECIPE["learning_starts"], batch_size=RECIPE["batch_size"],
        gamma=RECIPE["gamma"], train_freq=1, gradient_steps=RECIPE["gradient_steps"],
        target_update_interval=RECIPE["target_update_interval"],
        exploration_fraction=RECIPE["exploration_fraction"],
        exploration_final_eps=RECIPE["exploration_final_eps"],
        max_grad_norm=RECIPE["max_grad_norm"], seed=seed, verbose=0, device="cpu",
    )  # fmt: skip
    t0 = time.perf_counter()
    model.learn(total_timesteps=total_timesteps, progress_bar=False)
    wall = time.perf_counter() - t0
    env.close()
    train = {"wall_s": round(wall, 2), "env_steps_per_s": round(total_timesteps / wall, 2)}
    return train, model


def eval_sb3_in_highway_env(model, episodes: int, seed: int) -> dict:
    """Greedy SB3 policy on highway-fast-v0 seeds seed, seed + 1, ... (as
    examples/evaluate.py's highway-env mode)."""
    import gymnasium as gym
    import highway_env  # noqa: F401

    env = gym.make("highway-fast-v0")
    rets, crashes, lengths, speeds = [], [], [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        done, ret, length = False, 0.0, 0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(int(action))
            ret += reward
            length += 1
            speeds.append(info["speed"])
            done = terminated or truncated
        rets.append(ret)
        crashes.append(bool(info["crashed"]))
        lengths.append(length)
    env.close()
    return {"return": float(np.mean(rets)), "crash_rate": float(np.mean(crashes)),
            "speed": float(np.mean(speeds)), "episode_length": float(np.mean(lengths)),
            "episodes": episodes}  # fmt: skip


def run_jaxhighway(total_timesteps: int, seed: int) -> tuple[dict, dqn.Config, object]:
    config = dqn.Config(
        env_id="highway-fast-v0", num_envs=1, total_timesteps=total_timesteps, seed=seed,
        double_dqn=False, **RECIPE,
    )  # fmt: skip
    options = jaxhighway.compiler_options()
    train = jax.jit(jax.vmap(dqn.make_train(config)), compiler_options=options)
    keys = jax.random.split(jax.random.key(seed), 1)
    t0 = time.perf_counter()
    train = train.lower(keys).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = jax.block_until_ready(train(keys))
    wall = time.perf_counter() - t0
    stats = {
        "compile_s": round(compile_s, 2),
        "wall_s": round(wall, 2),
        "env_steps_per_s": round(total_timesteps / wall, 1),
    }
    return stats, config, out["runner_state"].train_state.params


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--total-timesteps", type=int, default=20_000)
    p.add_argument("--eval-episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-seed", type=int, default=10_000)
    p.add_argument("--out", default=str(REPO / "bench" / "results" / "dqn_vs_sb3"))
    args = p.parse_args()
    from evaluate import evaluate_in_highway_env

    print(f"jaxhighway DQN, {args.total_timesteps} env steps ...", flush=True)
    jh_train, config, params = run_jaxhighway(args.total_timesteps, args.seed)
    print(json.dumps(jh_train), flush=True)
    jh_eval_jax = evaluation.evaluate_policies(config, params, 512, args.eval_seed)
    seed_params = jax.tree.map(lambda x: x[0], params)
    jh_eval_hw = evaluate_in_highway_env(config, seed_params, args.eval_episodes, args.eval_seed)
    print("jaxhighway policy in highway-env:\n" + evaluation.format_table(jh_eval_hw), flush=True)

    print(f"SB3 DQN on highway-env, {args.total_timesteps} env steps ...", flush=True)
    sb3_train, model = run_sb3(args.total_timesteps, args.seed)
    print(json.dumps(sb3_train), flush=True)
    sb3_eval = eval_sb3_in_highway_env(model, args.eval_episodes, args.eval_seed)

    result = {
        "hardware": f"{platform.processor() or platform.machine()}, "
        f"{jax.device_count()} {jax.default_backend()} device(s)",
        "env": "highway-fast-v0 (1 controlled vehicle, 20 IDM vehicles)",
        "env_steps": args.total_timesteps,
        "recipe": {**RECIPE, "hidden_sizes": list(RECIPE["hidden_sizes"])},
        "jaxhighway": {
            "train": jh_train,
            "eval_in_highway_env": jh_eval_hw["greedy"],
            "eval_in_jaxhighway": jh_eval_jax["greedy"],
        },  # fmt: skip
        "sb3_highway_env": {"train": sb3_train, "eval_in_highway_env": sb3_eval},
        "baselines_in_highway_env": {k: jh_eval_hw[k] for k in ("random", "idle")},
        "wall_time_ratio": round(sb3_train["wall_s"] / jh_train["wall_s"], 1),
        "config": dataclasses.asdict(config),
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(result, indent=2))
    rows = [("jaxhighway DQN (jit, 1 env)", jh_train, jh_eval_hw["greedy"]),
            ("SB3 DQN on highway-env", sb3_train, sb3_eval)]  # fmt: skip
    lines = [
        f"DQN, highway-fast-v0, {args.total_timesteps} env steps, same hyperparameters; "
        f"greedy policies evaluated in highway-env on the same {args.eval_episodes} seeds.",
        "",
        "| trainer | train wall [s] | env-steps/s | return | crash rate | speed [m/s] |",
        "|---|---|---|---|---|---|",
    ]
    for name, t, e in rows:
        lines.append(f"| {name} | {t['wall_s']:.1f} | {t['env_steps_per_s']:,.0f} | "
                     f"{e['return']:.2f} | {e['crash_rate']:.1%} | {e['speed']:.2f} |")  # fmt: skip
    for k in ("random", "idle"):
        e = jh_eval_hw[k]
        lines.append(f"| {k} policy | - | - | {e['return']:.2f} | {e['crash_rate']:.1%} | "
                     f"{e['speed']:.2f} |")  # fmt: skip
    lines += ["", f"Wall-time ratio (SB3 / jaxhighway, training only): "
              f"{result['wall_time_ratio']}x; jaxhighway compile {jh_train['compile_s']:.1f} s "
              f"(not included). Hardware: {result['hardware']}."]  # fmt: skip
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
