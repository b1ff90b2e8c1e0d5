"""Train DQN on highway-fast-v0 (or IDQN on the multi-agent highway), then evaluate it.

Default: one controlled vehicle on highway-fast-v0 (20 IDM vehicles, 3 lanes), 32 envs,
Double DQN with a per-env replay buffer, the whole loop in `jit`; a few minutes on a
2-core CPU, compilation and evaluation included. `--multi-agent` trains IDQN (3 controlled
vehicles among 10 IDM vehicles on highway-v0, one shared Q-network), the setup of
train_ippo.py. Training runs in jitted chunks of iterations with one progress line per
chunk. Writes into `--run-dir`: config.json + checkpoint.msgpack (reload with
examples/evaluate.py), progress.csv (per chunk and seed), learning_curve.png and
summary.json (train timings, greedy eval and random/idle baselines on the same episodes).

    python examples/train_dqn.py
    python examples/train_dqn.py --multi-agent
"""

import csv
import dataclasses
import os
import sys
import time
from pathlib import Path

import jax
import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from algos import dqn, parallel, reporting  # noqa: E402
from algos.scalar_log import ScalarLog, check_wandb  # noqa: E402


@dataclasses.dataclass(frozen=True)
class Args(dqn.Config, parallel.DeviceArgs):
    """Train DQN / IDQN on highway, then evaluate greedy vs random/idle baselines."""

    run_dir: str | None = None
    """Output folder (default: runs/dqn_<env_id>__<seed>__<timestamp>)."""
    num_chunks: int = 40
    """Jitted chunks of iterations (one progress line each); total iterations are rounded
    down to a multiple of it."""
    eval_episodes: int = 512
    """Evaluation episodes per policy (greedy and the random/idle baselines)."""
    eval_seed: int = 10_000
    """Seed of the evaluation episodes (shared by all policies)."""
    tensorboard: bool = True
    """Also write each chunk's metrics (mean over seeds) as TensorBoard event files in
    <run_dir>/tensorboard (`tensorboard --logdir runs`)."""
    wandb: bool = False
    """Also log them to a Weights & Biases run (project "jaxhighway"; needs `pip install
    wandb`, WANDB_MODE=offline logs without an account)."""


def main():
    t_start = time.perf_counter()
    args = tyro.cli(Args)
    check_wandb(args.wandb)
    num_devices = parallel.start(args, args.num_envs)
    main = jax.process_index() == 0  # writes the run directory and evaluates
    say = print if main else lambda *a, **k: None
    iterations = max(args.total_timesteps // args.num_envs, 1)
    num_chunks = min(args.num_chunks, iterations)
    chunk = iterations // num_chunks
    iterations = chunk * num_chunks
    fields = {f.name: getattr(args, f.name) for f in dataclasses.fields(dqn.Config)}
    config = dqn.Config(**{**fields, "total_timesteps": iterations * args.num_envs})
    name = f"dqn_{config.resolved_env_id}{'_ma' if config.multi_agent else ''}"
    run_dir = Path(args.run_dir or f"runs/{name}__{args.seed}__{int(time.time())}")
    if main:
        run_dir.mkdir(parents=True, exist_ok=True)
    agents = config.num_agents
    say(f"{config.resolved_env_id}, {agents} agent(s): {iterations} iterations x "
          f"{config.num_envs} envs x {config.num_seeds} seed(s), {config.gradient_steps} "
          f"gradient step(s) of {config.batch_size} per iteration, on {num_devices} "
          f"{jax.devices()[0].platform.upper()} device(s), {jax.process_count()} "
          "process(es)")  # fmt: skip

    # COMPILE: init, and one chunk of `chunk` iterations (ahead of time, to time it).
    fns = dqn.make_train_fns(config, num_devices)
    keys = jax.random.split(jax.random.key(config.seed), config.num_seeds)
    t0 = time.perf_counter()
    runner_state, run_chunk = parallel.compile_chunks(
        fns.init, fns.iteration, keys, dqn.RunnerState.ENV_FIELDS, num_devices, chunk
    )
    compile_time = time.perf_counter() - t0
    say(f"compiled in {compile_time:.1f} s; writing to {run_dir}")

    # TRAIN: jitted chunks; log between them.
    history: dict[str, list] = {}
    t_train = time.perf_counter()
    events = ScalarLog(run_dir, config, args.tensorboard, args.wandb) if main else None
    with open(run_dir / "progress.csv" if main else os.devnull, "w", newline="") as f:
        writer = None
        for c in range(num_chunks):
            t0 = time.perf_counter()
            runner_state, stats = jax.block_until_ready(run_chunk(runner_state))
            sps = chunk * config.num_envs * config.num_seeds / (time.perf_counter() - t0)
            stats = parallel.host(stats)  # (num_seeds, chunk) each
            per_seed = [
                dqn.summarize(jax.tree.map(lambda x, s=s: x[s], stats), agents)
                for s in range(config.num_seeds)
            ]
            wall = time.perf_counter() - t_train
            for s, row in enumerate(per_seed):
                if writer is None:
                    writer = csv.writer(f)
                    writer.writerow(["chunk", "seed", "wall_s", "env_steps_per_s", *row])
                writer.writerow([c, s, round(wall, 2), round(sps), *row.values()])
            f.flush()
            if events:
                step = int(per_seed[0]["env_steps"])
                means = {f"train/{k}": np.mean([row[k] for row in per_seed]) for k in per_seed[0]}
                events.scalars(step, {**means, "train/env_steps_per_s": sps})
            for k in per_seed[0]:
                history.setdefault(k, []).append([row[k] for row in per_seed])
            cs = dqn.summarize(stats, agents)
            say(f"[{c + 1:>3}/{num_chunks}] env steps {cs['env_steps']:>9,d} | {sps:>6,.0f} "
                  f"env-steps/s | return {cs['episode_return']:6.2f} | crash "
                  f"{cs['crash_rate']:6.1%} | speed {cs['speed']:5.2f} | eps "
                  f"{cs['epsilon']:.2f} | loss {cs['loss']:.4f} "
                  f"| Q {cs['q_mean']:.2f}")  # fmt: skip
    train_time = time.perf_counter() - t_train
    if events:
        events.close()

    # SAVE, RENDER, EVALUATE, PLOT
    network_params = parallel.host(runner_state.train_state.params)
    if not main:
        return
    history_arr = {k: np.asarray(v).T for k, v in history.items()}  # (num_seeds, chunks)
    env_steps = iterations * config.num_envs * config.num_seeds
    train = {
        "env_steps": env_steps,
        "agent_steps": env_steps * agents,
        "gradient_steps": int(parallel.host(runner_state.train_state.gradient_steps).sum()),
        "wall_time_s": round(train_time + compile_time, 2),
        "compile_time_s": round(compile_time, 2),
        "train_loop_s": round(train_time, 2),
        "env_steps_per_s": round(env_steps / train_time, 1),
        "num_iterations": iterations,
        "num_seeds": config.num_seeds,
        "num_devices": num_devices,
    }
    reporting.finish_run(
        run_dir, config, network_params, history_arr, train, args.eval_episodes, args.eval_seed,
        t_start,
    )  # fmt: skip


if __name__ == "__main__":
    main()
