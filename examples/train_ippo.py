"""Train IPPO (one shared policy) on multi-agent highway-v0, then evaluate it.

Default: 3 controlled vehicles among 10 IDM vehicles, DiscreteMetaAction, Kinematics,
1024 envs; about 8-9 minutes on a 2-core CPU, compilation and evaluation included.
Training runs in jitted chunks of updates with one progress line per chunk. Writes into
`--run-dir`: config.json + checkpoint.msgpack (reload with examples/evaluate.py),
metrics.csv (per update and seed), progress.csv (per chunk), learning_curve.png and
summary.json (train timings, greedy eval and random/idle baselines on the same episodes).

    python examples/train_ippo.py --num-envs 1024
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
from algos import ippo, parallel, reporting  # noqa: E402
from algos.scalar_log import ScalarLog, check_wandb  # noqa: E402


@dataclasses.dataclass(frozen=True)
class ScriptArgs(parallel.DeviceArgs):
    """The script's own options (beside the algorithm's config)."""

    run_dir: str | None = None
    """Output folder (default: runs/<algo>_<env_id>__<seed>__<timestamp>)."""
    updates_per_chunk: int = 6
    """PPO updates per jitted chunk (one progress line per chunk); total updates are
    rounded down to a multiple of it."""
    eval_episodes: int = 512
    """Evaluation episodes per policy (greedy and the random/idle baselines)."""
    eval_seed: int = 10_000
    """Seed of the evaluation episodes (shared by all policies)."""
    tensorboard: bool = True
    """Also write each update's metrics (mean over seeds) as TensorBoard event files in
    <run_dir>/tensorboard (`tensorboard --logdir runs`)."""
    wandb: bool = False
    """Also log them to a Weights & Biases run (project "jaxhighway"; needs `pip install
    wandb`, WANDB_MODE=offline logs without an account)."""


@dataclasses.dataclass(frozen=True)
class Args(ippo.Config, ScriptArgs):
    """Train IPPO on multi-agent highway, then evaluate greedy vs random/idle baselines."""


def chunk_summary(m: dict[str, np.ndarray]) -> dict[str, float]:
    """Return and crash rate weighted by finished episodes, mean speed and entropy."""
    w = np.maximum(m["episodes"], 1)
    out = {k: float(np.sum(m[k] * w) / np.sum(w)) for k in ("episode_return", "crash_rate")}
    return {**out, "speed": float(m["speed"].mean()), "entropy": float(m["entropy"].mean())}


def main():
    run(tyro.cli(Args), ippo)


def run(args, algo) -> None:
    """Train `algo` (`algos.ippo` or `algos.mappo`) with `args` (its Config's fields and
    `ScriptArgs`') in jitted chunks, then save, evaluate and plot."""
    t_start = time.perf_counter()
    check_wandb(args.wandb)
    num_devices = parallel.start(args, args.num_envs)
    main = jax.process_index() == 0  # writes the run directory and evaluates
    say = print if main else lambda *a, **k: None
    steps_per_update = args.num_envs * args.num_steps
    num_updates = max(args.total_timesteps // steps_per_update, 1)
    chunk = min(args.updates_per_chunk, num_updates)
    num_chunks = num_updates // chunk
    num_updates = num_chunks * chunk
    fields = {f.name: getattr(args, f.name) for f in dataclasses.fields(algo.Config)}
    config = algo.Config(**{**fields, "total_timesteps": num_updates * steps_per_update})
    default_dir = f"runs/{algo.NAME}_{args.env_id}__{args.seed}__{int(time.time())}"
    run_dir = Path(args.run_dir or default_dir)
    if main:
        run_dir.mkdir(parents=True, exist_ok=True)
    say(f"{num_updates} updates x {steps_per_update} env steps x {args.num_seeds} seed(s)"
          f" on {num_devices} {jax.devices()[0].platform.upper()} device(s), "
          f"{jax.process_count()} process(es)")  # fmt: skip

    # COMPILE: init, and one chunk of `chunk` updates (ahead of time, to time it).
    fns = algo.make_train_fns(config, num_devices=num_devices)
    keys = jax.random.split(jax.random.key(config.seed), config.num_seeds)
    t0 = time.perf_counter()
    runner_state, run_chunk = parallel.compile_chunks(
        fns.init, fns.update_step, keys, ippo.RunnerState.ENV_FIELDS, num_devices, chunk
    )
    compile_time = time.perf_counter() - t0
    say(f"compiled in {compile_time:.1f} s; writing to {run_dir}")

    # TRAIN: jitted chunks; log between them.
    history, t_train = {}, time.perf_counter()
    events = ScalarLog(run_dir, config, args.tensorboard, args.wandb) if main else None
    out = (lambda name: run_dir / name) if main else (lambda name: os.devnull)
    with open(out("metrics.csv"), "w", newline="") as f_m, \
         open(out("progress.csv"), "w", newline="") as f_p:  # fmt: skip
        metrics_csv, progress_csv = csv.writer(f_m), csv.writer(f_p)
        progress_csv.writerow(["chunk", "env_steps", "wall_s", "env_steps_per_s",
                               "episode_return", "crash_rate", "speed", "entropy"])  # fmt: skip
        for c in range(num_chunks):
            t0 = time.perf_counter()
            runner_state, metrics = jax.block_until_ready(run_chunk(runner_state))
            sps = chunk * steps_per_update * config.num_seeds / (time.perf_counter() - t0)
            m = parallel.host(metrics)  # (num_seeds, chunk) each
            if c == 0:
                metrics_csv.writerow(["seed", "update", *m])
            for s, u in np.ndindex(config.num_seeds, chunk):
                metrics_csv.writerow([s, c * chunk + u, *(m[k][s, u] for k in m)])
            if events:
                for u in range(chunk):
                    means = {f"train/{k}": np.mean(v[:, u]) for k, v in m.items()}
                    events.scalars(int(m["env_steps"][0, u]), means)
            for k, v in m.items():
                history[k] = np.concatenate([history[k], v], axis=1) if k in history else v
            steps, cs = int(m["env_steps"][0, -1]), chunk_summary(m)
            wall = time.perf_counter() - t_train
            progress_csv.writerow([c, steps, round(wall, 2), round(sps), *cs.values()])
            f_m.flush(), f_p.flush()
            say(f"[{c + 1:>3}/{num_chunks}] env steps {steps:>9,d} | {sps:>6,.0f} env-steps/s"
                  f" | return {cs['episode_return']:6.2f} | crash {cs['crash_rate']:6.1%}"
                  f" | speed {cs['speed']:5.2f} | entropy {cs['entropy']:.3f}")  # fmt: skip
    train_time = time.perf_counter() - t_train
    if events:
        events.close()

    # SAVE, RENDER, EVALUATE, PLOT
    network_params = parallel.host(runner_state.train_state.params)
    if not main:
        return
    env_steps = num_updates * steps_per_update * config.num_seeds
    train = {
        "env_steps": env_steps,
        "agent_steps": env_steps * config.controlled_vehicles,
        "wall_time_s": round(train_time + compile_time, 2),
        "compile_time_s": round(compile_time, 2),
        "train_loop_s": round(train_time, 2),
        "env_steps_per_s": round(env_steps / train_time, 1),
        "num_updates": num_updates,
        "num_seeds": config.num_seeds,
        "num_devices": num_devices,
    }
    reporting.finish_run(
        run_dir, config, network_params, history, train, args.eval_episodes, args.eval_seed,
        t_start,
    )  # fmt: skip


if __name__ == "__main__":
    main()
