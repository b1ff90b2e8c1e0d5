"""The four-learner highway study in one command: tabular Q-learning on a hand-made danger
space, DQN on TimeToCollision, DQN on DiscreteAction and A2C on ContinuousAction.

One of the studies this project serves compares these four solutions on highway-v0 (4
lanes, 50 vehicles, 40 s, one controlled vehicle), each trained for hours in highway-env
and evaluated on 5 episodes. Here each trains on device (all four together take minutes)
and is then evaluated greedily on the same `--eval-episodes` episodes:

- `tabular_q`: `algos.tabular_q` with DiscreteMetaAction on `examples/danger_space.py`'s
  81-state danger index (a `jaxhighway.with_observation` env);
- `dqn_ttc`: `algos.dqn` with DiscreteMetaAction on the TimeToCollision grid;
- `dqn_discrete`: `algos.dqn` with DiscreteAction (5 x 5 (acceleration, steering)
  commands over [-5, 5] m/s2 x [-pi/4, pi/4]) on Kinematics;
- `a2c`: `algos.a2c` (SB3's A2C settings, a Gaussian policy) with ContinuousAction on
  Kinematics.

Writes into `--run-dir`: results.md / results.json (per solution: episode return mean and
standard deviation over the evaluation episodes as the study reports them, the 95%
interval of the mean, crash rate with its Wilson interval, speed, compile / train / eval
wall times and training env-steps/s, beside the study's reported returns), curves.csv
and curves.png (training return, crash rate and speed vs env steps and wall time).

    python examples/highway_study.py
    python examples/highway_study.py --solutions a2c --a2c.total-timesteps 4000000
"""

import dataclasses
import sys
import time
from pathlib import Path
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import danger_space  # noqa: E402
import marl_benchmark  # noqa: E402

from algos import a2c, dqn, evaluation, intervals, tabular_q  # noqa: E402
from jaxhighway import metrics  # noqa: E402

Solution = Literal["tabular_q", "dqn_ttc", "dqn_discrete", "a2c"]
SOLUTIONS: tuple[Solution, ...] = ("tabular_q", "dqn_ttc", "dqn_discrete", "a2c")
# The study's own results (highway-env, hours of training each, 5 evaluation episodes):
# episode return, mean +- standard deviation.
REPORTED = {"tabular_q": (38.62, 21.96), "dqn_ttc": (17.23, 11.05),
            "dqn_discrete": (26.01, 12.67), "a2c": (44.99, 16.26)}  # fmt: skip
TITLES = {
    "tabular_q": "tabular Q, DiscreteMetaAction, danger space",
    "dqn_ttc": "DQN, DiscreteMetaAction, TimeToCollision",
    "dqn_discrete": "DQN, DiscreteAction (25), Kinematics",
    "a2c": "A2C, ContinuousAction, Kinematics",
}
# highway-v0 as the study drives it: 4 lanes, 50 vehicles, 40 s, one controlled vehicle.
STUDY_ENV = {"env_id": "highway-v0", "controlled_vehicles": 1, "vehicles_count": 50}
DQNConfig, A2CConfig, TabularConfig = dqn.Config, a2c.Config, tabular_q.Config


@dataclasses.dataclass(frozen=True)
class Args:
    """The four solutions of the highway study, trained and evaluated on the same episodes."""

    solutions: tuple[Solution, ...] = SOLUTIONS
    eval_episodes: int = 512
    """Greedy-evaluation episodes per solution (the same episodes for all)."""
    eval_seed: int = 10_000
    points: int = 10
    """Points per learning curve (jitted chunks per solution)."""
    seed: int = 0
    run_dir: str | None = None
    """Output folder (default: runs/highway_study__<seed>__<timestamp>)."""
    tabular_q: TabularConfig = TabularConfig(num_envs=256, total_timesteps=512_000)
    """Tabular Q-learning's hyperparameters."""
    dqn_ttc: DQNConfig = DQNConfig(**STUDY_ENV, observation="TimeToCollision", num_envs=64,
                                   total_timesteps=512_000)  # fmt: skip
    """DQN on TimeToCollision (the env fields are the study's: keep them)."""
    dqn_discrete: DQNConfig = DQNConfig(**STUDY_ENV, action="DiscreteAction", num_envs=64,
                                        total_timesteps=512_000)  # fmt: skip
    """DQN on DiscreteAction (the env fields are the study's: keep them)."""
    a2c: A2CConfig = A2CConfig(**STUDY_ENV, num_envs=512, total_timesteps=2_048_000)
    """A2C on ContinuousAction (the env fields are the study's: keep them)."""


def check(args: Args) -> None:
    """Fail before anything is compiled."""
    for key in ("eval_episodes", "points"):
        if getattr(args, key) < 1:
            raise ValueError(f"{key} must be >= 1, got {getattr(args, key)}")
    if not args.solutions or len(set(args.solutions)) != len(args.solutions):
        raise ValueError(f"solutions: one or more of {list(SOLUTIONS)}, each once; got "
                         f"{args.solutions}")  # fmt: skip
    for name in args.solutions:
        config = getattr(args, name)
        per_call = config.num_envs * getattr(config, "num_steps", 1)
        if config.total_timesteps < per_call * args.points:
            raise ValueError(
                f"{name}.total_timesteps {config.total_timesteps} is below its {per_call} env "
                f"steps per iteration x points {args.points}"
            )


def train_tabular(config: tabular_q.Config, points: int):
    """Tabular Q on the danger space in `points` jitted chunks, progress printed.

    Returns:
        (env, env params, Q table, a run dict as `marl_benchmark.train`'s).
    """
    env, params = danger_space.make_danger_env(STUDY_ENV["env_id"], {
        "vehicles_count": STUDY_ENV["vehicles_count"]})  # fmt: skip
    fns = tabular_q.make_train_fns(config, env, params, danger_space.NUM_STATES)
    chunk = fns.num_iterations // points
    t0 = time.perf_counter()
    state = jax.jit(fns.init)(jax.random.key(config.seed))
    run_chunk = jax.jit(lambda s: jax.lax.scan(fns.iteration, s, None, chunk)).lower(state)
    run_chunk = run_chunk.compile()
    compile_s = time.perf_counter() - t0
    print(f"tabular_q: compiled in {compile_s:.1f} s; {points} x {chunk} iterations of "
          f"{config.num_envs} env steps", flush=True)  # fmt: skip
    curve, wall, t_train = {}, [], time.perf_counter()
    for c in range(points):
        state, m = jax.block_until_ready(run_chunk(state))
        wall.append(time.perf_counter() - t_train)
        m = jax.device_get(m)
        episodes = max(float(m["episodes"].sum()), 1.0)
        s = {"env_steps": int(m["env_steps"][-1]),
             "episode_return": float(m["return_sum"].sum()) / episodes,
             "crash_rate": float(m["crash_sum"].sum()) / episodes,
             "speed": float(m["speed_sum"].sum()) / max(float(m["valid_sum"].sum()), 1.0),
             }  # fmt: skip
        for k in ("env_steps", "episode_return", "crash_rate", "speed"):
            curve.setdefault(k, []).append([s[k]])
        print(f"[tabular_q {c + 1:>2}/{points}] env steps {s['env_steps']:>9,d} | "
              f"{wall[-1]:6.0f} s | return {s['episode_return']:6.2f} | crash "
              f"{s['crash_rate']:6.1%} | cells visited {int(m['visited_cells'][-1])}",
              flush=True)  # fmt: skip
    env_steps = points * chunk * config.num_envs
    run = {"curve": {k: np.array(v) for k, v in curve.items()}, "wall_s": np.array(wall),
           "compile_s": round(compile_s, 1), "train_s": round(wall[-1], 1),
           "env_steps": env_steps, "env_steps_per_s": round(env_steps / wall[-1])}  # fmt: skip
    return env, params, state.q, run


def evaluate(env, env_params, policy, args: Args) -> dict:
    """Greedy episodes of `policy(key, obs)`: return mean / std over episodes, the 95%
    interval of the mean, crash rate (Wilson interval), speed, the fraction of episodes
    that left the road at some step and of steps driven on the road (highway-v0 pays no
    reward off the road)."""
    t0 = time.perf_counter()
    rollout = jax.jit(lambda key: metrics.rollout(env, env_params, policy, key, args.eval_episodes))
    record, ret = jax.block_until_ready(rollout(jax.random.key(args.eval_seed)))
    ret = np.asarray(ret)[:, 0]
    m = evaluation.episode_metrics(record, jnp.asarray(ret)[:, None],
                                   1 / env.env_config.policy_frequency)  # fmt: skip
    crash = float(m["crash_rate"])
    mean, lo, hi = intervals.mean_interval(ret)
    on_road = float(jnp.sum(record.on_road & record.valid) / jnp.maximum(jnp.sum(record.valid), 1))
    return {"return_mean": float(mean), "return_std": float(ret.std()),
            "return_ci": (float(lo), float(hi)), "crash_rate": crash,
            "crash_ci": intervals.wilson(crash, len(ret)), "speed": float(m["speed"]),
            "off_road_rate": float(m["driving"]["off_road_rate"]), "on_road_steps": on_road,
            "episode_length": float(m["episode_length"]),
            "eval_s": round(time.perf_counter() - t0, 1)}  # fmt: skip


def run_solution(name: str, args: Args) -> tuple[dict, dict]:
    """Train and evaluate one solution: (run dict, evaluation dict)."""
    if name == "tabular_q":
        config = dataclasses.replace(args.tabular_q, seed=args.seed)
        env, env_params, q, run = train_tabular(config, args.points)
        policy = lambda key, obs: tabular_q.greedy_action(q, obs)  # noqa: E731
        return run, evaluate(env, env_params, policy, args)
    algo = a2c if name == "a2c" else dqn
    config = dataclasses.replace(getattr(args, name), seed=args.seed, num_seeds=1)
    params, run = marl_benchmark.train(name, algo, config, 1, args.points)
    params = jax.tree.map(lambda x: x[0], params)
    act = evaluation.make_policy(config)
    env, env_params = algo.make_env(config)
    policy = lambda key, obs: act(params, obs, key, 0)  # noqa: E731
    return run, evaluate(env, env_params, policy, args)


def table(evals: dict, runs: dict, args: Args, total_s: float) -> str:
    lines = ["| solution | return, mean +- std | 95% CI of the mean | crash rate (95% CI) | "
             "speed [m/s] | steps on the road | study's return (hours, 5 episodes) | "
             "compile | train | env-steps/s |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for name, e in evals.items():
        r, rep = runs[name], REPORTED[name]
        lines.append(
            f"| {TITLES[name]} | {e['return_mean']:.2f} +- {e['return_std']:.2f} | "
            f"{e['return_ci'][0]:.2f}-{e['return_ci'][1]:.2f} | {e['crash_rate']:.1%} "
            f"({e['crash_ci'][0]:.1%}-{e['crash_ci'][1]:.1%}) | {e['speed']:.2f} | "
            f"{e['on_road_steps']:.1%} | {rep[0]:.2f} +- {rep[1]:.2f} | "
            f"{r['compile_s']:.0f} s | {r['train_s']:.0f} s | "
            f"{r['env_steps_per_s']:,} |"
        )
    steps = ", ".join(f"{n} {runs[n]['env_steps']:,}" for n in evals)
    lines += ["", f"highway-v0 (4 lanes, 50 vehicles, 40 s), one controlled vehicle; env steps: "
              f"{steps}; greedy evaluation on the same {args.eval_episodes} episodes. "
              f"Whole run: {total_s / 60:.1f} min."]  # fmt: skip
    return "\n".join(lines)


def main():
    t_start = time.perf_counter()
    args = tyro.cli(Args)
    check(args)
    run_dir = Path(args.run_dir or f"runs/highway_study__{args.seed}__{int(time.time())}")
    run_dir.mkdir(parents=True, exist_ok=True)
    runs, evals = {}, {}
    for name in args.solutions:
        runs[name], evals[name] = run_solution(name, args)
        e = evals[name]
        print(f"{name}: greedy return {e['return_mean']:.2f} +- {e['return_std']:.2f}, crash "
              f"{e['crash_rate']:.1%} on {args.eval_episodes} episodes", flush=True)  # fmt: skip
    total_s = time.perf_counter() - t_start
    marl_benchmark.plot_curves(run_dir / "curves.png", runs, "highway study: training episodes "
                               "(exploring policies), one seed each")  # fmt: skip
    summary = {"args": dataclasses.asdict(args), "total_s": round(total_s, 1), "eval": evals,
               "reported": REPORTED}  # fmt: skip
    marl_benchmark.write_results(run_dir, runs, table(evals, runs, args, total_s), summary)


if __name__ == "__main__":
    main()
