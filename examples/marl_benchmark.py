"""The multi-agent benchmark: IDQN vs IPPO vs MAPPO, several seeds each, one command.

3 controlled vehicles among 10 IDM vehicles on highway-v0 by default (any scenario id with
--env-id). Each algorithm trains `--num-seeds` seeds vmapped together, for the same env-step
budget per seed, with its own default hyperparameters (`--ippo.*`, `--mappo.*`, `--idqn.*`
change them; the shared options override theirs). Then every seed's greedy policy drives
the same `--eval-episodes` episodes, and each algorithm's best seed (by that return) also
drives `--highway-env-episodes` episodes in real highway-env. Writes into `--run-dir`:

- curves.csv: per algorithm, seed and chunk: env steps, training wall time, per-agent
  return, crash rate and speed of the episodes that ended while training (exploring);
- curves.png: their mean over seeds with 95% t-intervals, vs env steps and vs wall time;
- results.md / results.json: the final table (greedy evaluation, mean over seeds with 95%
  t-intervals; the best seed in highway-env with 95% intervals over its episodes; the
  random and idle baselines; compile, train and whole-experiment wall times).

    python examples/marl_benchmark.py
    python examples/marl_benchmark.py --algos ippo mappo --num-seeds 8
"""

import csv
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Literal

import jax
import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from algos import dqn, evaluation, intervals, ippo, mappo, parallel  # noqa: E402
from algos.common import EnvId  # noqa: E402

AlgoName = Literal["idqn", "ippo", "mappo"]
ALGOS = {"idqn": dqn, "ippo": ippo, "mappo": mappo}
# The algorithms' configs under names the fields of `Args` (named after the algorithms) leave free.
IPPOConfig, MAPPOConfig, IDQNConfig = ippo.Config, mappo.Config, dqn.Config
CURVES = (("episode_return", "per-agent return"), ("crash_rate", "per-agent crash rate"),
          ("speed", "speed [m/s]"))  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Args:
    """IDQN vs IPPO vs MAPPO on one multi-agent scenario, several seeds each."""

    env_id: EnvId = "highway-v0"
    controlled_vehicles: int = 3
    vehicles_count: int | None = None
    """Uncontrolled vehicles (None: 10 where the scenario has the key, its own traffic
    elsewhere)."""
    duration: int | None = None
    """Episode time limit [s] (None: the env id's default)."""
    total_timesteps: int = 1_048_576
    """Env steps per seed, the same budget for every algorithm."""
    num_seeds: int = 5
    """Training seeds per algorithm, vmapped together."""
    seed: int = 0
    algos: tuple[AlgoName, ...] = ("idqn", "ippo", "mappo")
    points: int = 16
    """Points per learning curve (jitted chunks per algorithm)."""
    eval_episodes: int = 512
    """Greedy-evaluation episodes per seed (the same episodes for every seed and algorithm)."""
    eval_seed: int = 10_000
    highway_env_episodes: int = 50
    """Episodes of each algorithm's best seed in real highway-env (0: skip; needs
    highway-env==1.12.1, the test extra)."""
    num_devices: int | None = None
    """Devices each training run's envs are split over (None: every core / GPU)."""
    run_dir: str | None = None
    """Output folder (default: runs/marl_benchmark_<env_id>__<seed>__<timestamp>)."""
    ippo: IPPOConfig = IPPOConfig()
    """IPPO's own hyperparameters."""
    mappo: MAPPOConfig = MAPPOConfig()
    """MAPPO's own hyperparameters."""
    idqn: IDQNConfig = IDQNConfig(multi_agent=True)
    """IDQN's own hyperparameters."""


def algo_config(args: Args, name: str):
    """The algorithm's config with the shared options applied."""
    shared = {
        "env_id": args.env_id, "controlled_vehicles": args.controlled_vehicles,
        "vehicles_count": args.vehicles_count, "duration": args.duration,
        "total_timesteps": args.total_timesteps, "num_seeds": args.num_seeds, "seed": args.seed,
    }  # fmt: skip
    return dataclasses.replace(getattr(args, name), **shared)


def check(args: Args) -> None:
    """Fail before anything is compiled: bad counts, and highway-env missing when needed."""
    for key in ("num_seeds", "points", "eval_episodes", "total_timesteps"):
        if getattr(args, key) < 1:
            raise ValueError(f"{key} must be >= 1, got {getattr(args, key)}")
    if args.highway_env_episodes < 0:
        raise ValueError(f"highway_env_episodes must be >= 0, got {args.highway_env_episodes}")
    if not args.algos or len(set(args.algos)) != len(args.algos):
        raise ValueError(f"algos: one or more of idqn, ippo, mappo, each once; got {args.algos}")
    for name in args.algos:
        config = algo_config(args, name)
        per_call = config.num_envs * (1 if name == "idqn" else config.num_steps)
        if args.total_timesteps < per_call * args.points:
            raise ValueError(
                f"total_timesteps {args.total_timesteps} is below {name}'s "
                f"{per_call} env steps per iteration x points {args.points}"
            )
        if args.highway_env_episodes:
            evaluation.highway_env_config(config)  # raises where highway-env has no equivalent
    if args.highway_env_episodes:
        try:
            import highway_env  # noqa: F401
        except ImportError:
            raise ValueError(
                'highway_env_episodes > 0 needs highway-env==1.12.1 (pip install -e ".[test]"); '
                "or pass --highway-env-episodes 0"
            ) from None


def curve_point(algo, m: dict[str, np.ndarray], num_agents: int) -> dict[str, np.ndarray]:
    """One chunk's training statistics per seed of `algo` (`algos.dqn`, or a PPO learner):
    (num_seeds,) env steps, and per-agent return, crash rate (of the episodes that ended
    in the chunk) and speed."""
    if algo is dqn:
        rows = [dqn.summarize({k: v[s] for k, v in m.items()}, num_agents)
                for s in range(m["env_steps"].shape[0])]  # fmt: skip
        return {k: np.array([r[k] for r in rows]) for k in ("env_steps", *dict(CURVES))}
    w = np.maximum(m["episodes"], 1)
    point = {k: np.sum(m[k] * w, axis=1) / np.sum(w, axis=1) for k in ("episode_return",
                                                                      "crash_rate")}  # fmt: skip
    return {"env_steps": m["env_steps"][:, -1], **point, "speed": m["speed"].mean(axis=1)}


def train(name: str, algo, config, num_devices: int, points: int) -> tuple[object, dict]:
    """Train `config.num_seeds` seeds of `algo` (`algos.dqn`, `ippo`, `mappo`, `a2c`)
    together in `points` jitted chunks, printing a progress line (labelled `name`) each.

    Returns:
        (network params with a leading seed axis, {"curve": {key: (points, num_seeds)},
        "wall_s": (points,) training wall time at each point, timings}).
    """
    if algo is dqn:
        fns = dqn.make_train_fns(config, num_devices)
        step, fields, per_call = fns.iteration, dqn.RunnerState.ENV_FIELDS, config.num_envs
        calls = fns.num_iterations
    else:
        fns = algo.make_train_fns(config, num_devices=num_devices)
        step, fields = fns.update_step, ippo.RunnerState.ENV_FIELDS
        per_call, calls = config.num_envs * config.num_steps, fns.num_updates
    chunk = calls // points
    keys = jax.random.split(jax.random.key(config.seed), config.num_seeds)
    t0 = time.perf_counter()
    state, run_chunk = parallel.compile_chunks(fns.init, step, keys, fields, num_devices, chunk)
    compile_s = time.perf_counter() - t0
    print(
        f"{name}: compiled in {compile_s:.1f} s; {points} x {chunk} iterations of {per_call} "
        f"env steps x {config.num_seeds} seeds on {num_devices} device(s)",
        flush=True,
    )
    curve: dict[str, list] = {}
    wall = []
    t_train = time.perf_counter()
    for c in range(points):
        state, m = jax.block_until_ready(run_chunk(state))
        point = curve_point(algo, parallel.host(m), config.num_agents)
        wall.append(time.perf_counter() - t_train)
        for k, v in point.items():
            curve.setdefault(k, []).append(v)
        r, lo, hi = intervals.mean_interval(point["episode_return"])
        print(f"[{name} {c + 1:>2}/{points}] env steps {int(point['env_steps'][0]):>9,d} | "
              f"{wall[-1]:6.0f} s | return {r:6.2f} ({lo:5.2f}-{hi:5.2f}) | crash "
              f"{point['crash_rate'].mean():6.1%} | speed {point['speed'].mean():5.2f}",
              flush=True)  # fmt: skip
    env_steps = points * chunk * per_call * config.num_seeds
    timing = {"compile_s": round(compile_s, 1), "train_s": round(wall[-1], 1),
              "env_steps": env_steps, "env_steps_per_s": round(env_steps / wall[-1])}  # fmt: skip
    params = parallel.host(state.train_state.params)
    return params, {"curve": {k: np.array(v) for k, v in curve.items()},
                    "wall_s": np.array(wall), **timing}  # fmt: skip


def evaluate(name: str, config, params, args: Args) -> dict:
    """Greedy eval of every seed (and the baselines); the best seed in highway-env."""
    t0 = time.perf_counter()
    results = evaluation.evaluate_policies(config, params, args.eval_episodes, args.eval_seed)
    per_seed = results["greedy"]["per_seed"]
    out = {
        "per_seed": per_seed,
        **{k: intervals.mean_interval(per_seed[k]) for k in evaluation.EVAL_METRICS},
        "crash_rate": tuple(np.clip(intervals.mean_interval(per_seed["crash_rate"]), 0, 1)),
        "baselines": {
            p: {k: results[p][k] for k in evaluation.EVAL_METRICS} for p in ("random", "idle")
        },  # fmt: skip
        "best_seed": int(np.argmax(per_seed["return"])),
        "eval_s": round(time.perf_counter() - t0, 1),
    }
    if args.highway_env_episodes:
        t0 = time.perf_counter()
        best = jax.tree.map(lambda x: x[out["best_seed"]], params)
        record, ret = evaluation.highway_env_rollouts(
            config, best, args.highway_env_episodes, args.eval_seed
        )
        env, _ = evaluation.algo_of(config).make_env(config)
        hw = evaluation.episode_metrics(record, ret, 1 / env.env_config.policy_frequency)
        n = ret.size  # agent-episodes
        out["highway_env"] = {
            "episodes": args.highway_env_episodes,
            "return": intervals.mean_interval(ret.mean(axis=1)),
            "crash_rate": (float(hw["crash_rate"]), *intervals.wilson(float(hw["crash_rate"]), n)),
            "speed": float(hw["speed"]),
            "seconds": round(time.perf_counter() - t0, 1),
        }
        print(f"{name}: best seed {out['best_seed']} in highway-env: return "
              f"{out['highway_env']['return'][0]:.2f}, crash {hw['crash_rate']:.1%} over "
              f"{args.highway_env_episodes} episodes", flush=True)  # fmt: skip
    return out


TITLE = "training episodes (exploring policies): mean over seeds, 95% t-interval"


def plot_curves(path: Path, runs: dict, title: str = TITLE) -> None:
    """Mean over seeds with 95% t-bands, vs env steps (top) and wall time (bottom)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(CURVES), figsize=(15, 7.5))
    for name, run in runs.items():
        x_steps = run["curve"]["env_steps"].mean(axis=1)
        for col, (key, title) in enumerate(CURVES):
            mean, lo, hi = intervals.mean_interval(run["curve"][key], axis=1)
            for row, x in enumerate((x_steps, run["wall_s"])):
                ax = axes[row, col]
                ax.plot(x, mean, label=name.upper())
                ax.fill_between(x, lo, hi, alpha=0.25)
                ax.set(title=title, xlabel=("env steps per seed", "training wall time [s]")[row])
    axes[0, 0].legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write_curves_csv(path: Path, runs: dict) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["algo", "seed", "point", "env_steps", "wall_s", *dict(CURVES)])
        for name, run in runs.items():
            c = run["curve"]
            for p, s in np.ndindex(c["env_steps"].shape):
                w.writerow([name, s, p, int(c["env_steps"][p, s]), round(run["wall_s"][p], 2),
                            *(round(float(c[k][p, s]), 5) for k in dict(CURVES))])  # fmt: skip


def table(args: Args, runs: dict, evals: dict, total_s: float) -> str:
    """The final markdown table."""
    ci = lambda t, f: f"{f.format(t[0])} ({f.format(t[1])} to {f.format(t[2])})"  # noqa: E731
    n = args.num_seeds
    head = (f"| algorithm | return, {n} seeds | crash rate | speed [m/s] | best seed: return "
            "in jaxhighway | in highway-env | crash rate in jaxhighway | in highway-env | "
            "compile | train | env-steps/s |")  # fmt: skip
    lines = [head, "|---|" + "---:|" * 10]
    for name, e in evals.items():
        hw, best = e.get("highway_env"), e["best_seed"]
        own = (f"{e['per_seed']['return'][best]:.2f}", f"{e['per_seed']['crash_rate'][best]:.1%}")
        hw_cells = (ci(hw["return"], "{:.2f}"), ci(hw["crash_rate"], "{:.1%}")) if hw else "--"
        r = runs[name]
        lines.append(f"| {name.upper()} | {ci(e['return'], '{:.2f}')} | "
                     f"{ci(e['crash_rate'], '{:.1%}')} | {ci(e['speed'], '{:.2f}')} | "
                     f"{own[0]} | {hw_cells[0]} | {own[1]} | {hw_cells[1]} | "
                     f"{r['compile_s']:.0f} s | {r['train_s']:.0f} s | "
                     f"{r['env_steps_per_s']:,} |")  # fmt: skip
    base = next(iter(evals.values()))["baselines"]
    for policy, b in base.items():
        lines.append(f"| {policy} policy | {b['return']:.2f} | {b['crash_rate']:.1%} | "
                     f"{b['speed']:.2f} |" + " |" * 7)  # fmt: skip
    hw_n = args.highway_env_episodes
    lines += ["", f"{args.env_id}, {args.controlled_vehicles} controlled vehicles, "
              f"{args.total_timesteps:,} env steps per seed; greedy evaluation on "
              f"{args.eval_episodes} episodes per seed, mean over seeds with its 95% "
              f"t-interval; best seed: the one with the highest of those returns, also on "
              f"{hw_n} highway-env episodes (return: t-interval over episodes, crash rate: "
              "Wilson interval over agent-episodes). Whole experiment: "
              f"{total_s / 60:.1f} min."]  # fmt: skip
    return "\n".join(lines)


def write_results(run_dir: Path, runs: dict, md: str, summary: dict) -> None:
    """curves.csv, results.md and results.json (`summary` plus each run's timings) into
    `run_dir`, and the table on stdout."""
    write_curves_csv(run_dir / "curves.csv", runs)
    (run_dir / "results.md").write_text(md + "\n")
    train = {k: {t: v for t, v in r.items() if t not in ("curve", "wall_s")}
             for k, r in runs.items()}  # fmt: skip
    to_json = lambda x: x.tolist() if isinstance(x, np.ndarray) else float(x)  # noqa: E731
    text = json.dumps({**summary, "train": train}, indent=2, default=to_json)
    (run_dir / "results.json").write_text(text)
    print(md)
    print(f"wrote {run_dir}")


def main():
    t_start = time.perf_counter()
    args = tyro.cli(Args)
    check(args)
    num_devices = parallel.use_devices(
        args.num_devices, min(algo_config(args, a).num_envs for a in args.algos)
    )
    run_dir = Path(args.run_dir or f"runs/marl_benchmark_{args.env_id}__{args.seed}__"
                                   f"{int(time.time())}")  # fmt: skip
    run_dir.mkdir(parents=True, exist_ok=True)
    runs, evals = {}, {}
    for name in args.algos:
        config = algo_config(args, name)
        params, runs[name] = train(name, ALGOS[name], config, num_devices, args.points)
        evals[name] = evaluate(name, config, params, args)
        evaluation.save_checkpoint(run_dir / name, config, params)
    total_s = time.perf_counter() - t_start
    plot_curves(run_dir / "curves.png", runs)
    summary = {"args": dataclasses.asdict(args), "num_devices": num_devices,
               "total_s": round(total_s, 1), "eval": evals}  # fmt: skip
    write_results(run_dir, runs, table(args, runs, evals, total_s), summary)


if __name__ == "__main__":
    main()
