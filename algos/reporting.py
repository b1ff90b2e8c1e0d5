"""Host-side reporting shared by the training scripts: checkpoint, rollout GIF, evaluation,
learning curve, summary.json and the final table."""

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from algos import evaluation
from jaxhighway import video

CURVE_PANELS = (("episode_return", "mean per-agent return"),
                ("crash_rate", "per-agent crash rate"), ("speed", "mean speed [m/s]"))  # fmt: skip


def plot_curve(
    path: Path, history: dict[str, np.ndarray], results: dict, x_key: str = "env_steps"
) -> None:
    """Training curves (one line per seed; `history[k]` is (num_seeds, points)) of return,
    crash rate and speed, with the evaluation results as horizontal lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    for ax, (key, title) in zip(axes, CURVE_PANELS, strict=True):
        for s, (x, y) in enumerate(zip(history[x_key], history[key], strict=True)):
            ax.plot(x, y, label=f"train seed {s} (exploring)")
        eval_key = {"episode_return": "return"}.get(key, key)
        for (policy, r), style in zip(results.items(), ("-", "--", ":"), strict=True):
            ax.axhline(r[eval_key], color="k", ls=style, lw=0.8, label=f"eval {policy}")
        ax.set(title=title, xlabel="env steps")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_summary(
    run_dir: Path,
    config: Any,
    train: dict[str, Any],
    results: dict[str, dict],
    eval_time: float,
    t_start: float,
) -> dict[str, Any]:
    """summary.json: `train` timings, greedy `eval`, `baselines` (random, idle), config."""
    summary = {
        "algo": evaluation.algo_of(config).NAME,
        "train": train,
        "eval": results["greedy"],
        "baselines": {"random": results["random"], "idle": results["idle"]},
        "eval_time_s": round(eval_time, 2),
        "total_wall_time_s": round(time.perf_counter() - t_start, 2),
        "config": dataclasses.asdict(config),
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def print_final(summary: dict[str, Any], results: dict, episodes: int) -> None:
    t = summary["train"]
    print(f"\ntrain {t['train_loop_s']:.0f} s + compile {t['compile_time_s']:.0f} s "
          f"({t['env_steps_per_s']:,.0f} env-steps/s), eval {summary['eval_time_s']:.0f} s, "
          f"total {summary['total_wall_time_s']:.0f} s")  # fmt: skip
    print(f"greedy vs baselines, {episodes} episodes, per-agent metrics:")
    print(evaluation.format_table(results))


def checkpoint_policy(config: Any, network_params: Any, seed_index: int = 0):
    """(env, env_params, policy) of a trained run's greedy policy, `policy(key, obs) ->
    action`; `network_params` has a leading seed axis, as `evaluation.load_checkpoint`
    returns it."""
    env, env_params = evaluation.algo_of(config).make_env(config)
    act = evaluation.make_policy(config)
    params = jax.tree.map(lambda x: x[seed_index], network_params)

    def policy(key, obs):
        return act(params, obs, key, 0)  # 0: greedy

    return env, env_params, policy


def write_rollout_gif(
    run_dir: str | Path, config: Any, network_params: Any, seed: int = 0, **kwargs: Any
) -> dict:
    """Write `<run_dir>/rollout.gif`: one episode of the greedy policy of training seed 0.
    `kwargs` go to `jaxhighway.video.rollout_gif`."""
    env, env_params, policy = checkpoint_policy(config, network_params)
    path = Path(run_dir) / "rollout.gif"
    return video.rollout_gif(env, env_params, policy, jax.random.key(seed), path, **kwargs)


def finish_run(
    run_dir: Path,
    config: Any,
    network_params: Any,
    history: dict[str, np.ndarray],
    train: dict[str, Any],
    eval_episodes: int,
    eval_seed: int,
    t_start: float,
) -> dict[str, Any]:
    """After training: checkpoint, rollout.gif, greedy vs random/idle evaluation on the same
    `eval_episodes` episodes, learning_curve.png, summary.json and the final table."""
    evaluation.save_checkpoint(run_dir, config, network_params)
    write_rollout_gif(run_dir, config, network_params, seed=eval_seed)
    t0 = time.perf_counter()
    results = evaluation.evaluate_policies(config, network_params, eval_episodes, eval_seed)
    eval_time = time.perf_counter() - t0
    plot_curve(run_dir / "learning_curve.png", history, results)
    summary = write_summary(run_dir, config, train, results, eval_time, t_start)
    print_final(summary, results, eval_episodes)
    return summary
