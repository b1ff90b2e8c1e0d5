"""Social agents: train an ego against each traffic model, test it against every model.

Trains one IPPO ego per traffic model (IDM, Linear, Aggressive, Defensive, and the mixture
of the four), all five in one vmapped run: the traffic model is a parameter
(`params.behavior.mixture`), so one compilation serves every model. Then evaluates every
trained ego against every model on the same `--eval-episodes` episodes and writes, into
`--run-dir`:

- cross_evaluation.json: every metric of `jaxhighway.metrics` per (train, test) cell;
- tables.md: the train x test tables (completion, collision, off-road, collision types,
  speed, |acceleration| bins, headway, TTC, density), rows = trained against;
- heatmaps.png: the main tables as heat maps;
- with --highway-env-episodes N > 0, the ego trained against each highway-env class also
  drives N episodes in real highway-env among that class (`parity.driving_metrics`).

    python examples/cross_evaluate.py                      # highway-fast-v0, 1 ego + 20
    python examples/cross_evaluate.py --env-id highway-v0 --total-timesteps 1000000
"""

import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import jaxhighway  # noqa: E402
from algos import evaluation, intervals, ippo, parallel  # noqa: E402
from algos.common import TRAFFIC_MODELS, EnvId  # noqa: E402
from jaxhighway import behaviors, metrics  # noqa: E402

MODELS = ("IDMVehicle", "LinearVehicle", "AggressiveVehicle", "DefensiveVehicle", "mixture")


@dataclasses.dataclass(frozen=True)
class Args(ippo.Config):
    """Train an IPPO ego against each traffic model and cross-evaluate them."""

    env_id: EnvId = "highway-fast-v0"
    controlled_vehicles: int = 1
    vehicles_count: int | None = 20
    traffic: TRAFFIC_MODELS = "mixture"
    """Kept "mixture": the run needs every class's code path (the mixture is a param)."""
    num_envs: int = 256
    total_timesteps: int = 327_680
    """Env steps per trained ego."""
    num_devices: int | None = None
    """Devices the training envs and gradients are split over (None: all local ones, one
    per CPU core or each GPU; 1: one multi-threaded device)."""
    run_dir: str | None = None
    """Output folder (default: runs/cross_evaluate_<env_id>__<seed>__<timestamp>)."""
    eval_episodes: int = 512
    """Episodes per (train, test) cell, the same episodes for every cell."""
    eval_seed: int = 10_000
    highway_env_episodes: int = 32
    """Episodes in real highway-env per pure class (0: skip)."""
    randomize_behavior: bool = False
    """Draw each linear driver's parameters at reset, as highway-env's highway does. Then
    Aggressive and Defensive drivers share LinearVehicle's ranges and differ from plain
    Linear ones only in their MOBIL gain; by default each keeps its class parameters."""


def mixture_params(params, model: str, randomize: bool):
    """`params` with the traffic of `model` (a class name, or "mixture")."""
    weights = np.ones(4) / 4 if model == "mixture" else np.eye(4)[behaviors.class_id(model)]
    behavior = params.behavior.replace(mixture=weights, randomize=randomize)
    return params.replace(behavior=behavior)


def stack(trees):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


def train_all(
    config: ippo.Config, env_params, randomize: bool, num_devices: int = 1
) -> tuple[object, dict]:
    """Train one ego per model in one vmapped run, its envs split over `num_devices`
    devices; (network params (models, ...), timings)."""
    fns = ippo.make_train_fns(config, num_devices=num_devices)
    num_updates = config.total_timesteps // (config.num_steps * config.num_envs)
    chunk = max(num_updates // 8, 1)
    num_chunks = num_updates // chunk
    keys = jax.random.split(jax.random.key(config.seed), len(MODELS))
    t0 = time.perf_counter()
    # One init per model (one compilation), then stacked: a vmapped init over the five
    # params sets intermittently wedged XLA:CPU's thread pool on 2 cores.
    init = jax.jit(fns.init)
    state = stack(
        [
            init(k, mixture_params(env_params, m, randomize))
            for k, m in zip(keys, MODELS, strict=True)
        ]
    )
    mesh, fields = parallel.mesh(num_devices), ippo.RunnerState.ENV_FIELDS
    state = jax.block_until_ready(parallel.place(state, fields, mesh))
    run_chunk = parallel.chunk_runner(fns.update_step, state, fields, mesh, chunk,
                                      jaxhighway.compiler_options())  # fmt: skip
    run_chunk = run_chunk.lower(state).compile()
    compile_s = time.perf_counter() - t0
    print(f"compiled in {compile_s:.1f} s; training {len(MODELS)} egos x {num_updates} updates")
    t0 = time.perf_counter()
    for c in range(num_chunks):
        state, m = jax.block_until_ready(run_chunk(state))
        done = np.maximum(np.asarray(m["episodes"]), 1)
        ret = (np.asarray(m["episode_return"]) * done).sum(1) / done.sum(1)
        crash = (np.asarray(m["crash_rate"]) * done).sum(1) / done.sum(1)
        print(f"[{c + 1}/{num_chunks}] " + " | ".join(
            f"{name[:4]} R {r:5.2f} crash {k:4.0%}" for name, r, k in zip(MODELS, ret, crash,
                                                                          strict=True)
        ), flush=True)  # fmt: skip
    train_s = time.perf_counter() - t0
    steps = num_chunks * chunk * config.num_steps * config.num_envs * len(MODELS)
    timing = {"compile_s": round(compile_s, 1), "train_s": round(train_s, 1),
              "env_steps": steps, "env_steps_per_s": round(steps / train_s)}  # fmt: skip
    return jax.device_get(state.train_state.params), timing


def cross_evaluate(config, env_params, network_params, episodes, seed, randomize) -> dict:
    """Every metric per (train, test) cell: nested lists [train][test]."""
    env, _ = ippo.make_env(config)
    act = evaluation.make_policy(config)
    period = 1 / env.env_config.policy_frequency
    steps = env.episode_step_bound(env_params)
    params = stack([mixture_params(env_params, m, randomize) for m in MODELS])

    def cell(net, test_params):
        def policy(key, obs):
            return act(net, obs, key, 0)  # greedy

        key = jax.random.key(seed)
        record, ret = metrics.rollout(env, test_params, policy, key, episodes, steps)
        return {**metrics.summarize(record, period), "return": jnp.mean(ret)}

    grid = jax.jit(jax.vmap(jax.vmap(cell, (None, 0)), (0, None)))
    return jax.tree.map(lambda x: np.asarray(x).round(4).tolist(),
                        jax.device_get(grid(network_params, params)))  # fmt: skip


def highway_env_check(config, network_params, episodes: int, seed: int, randomize: bool) -> dict:
    """The ego trained against each highway-env class, among that class in highway-env."""
    from parity.mixed_traffic import use_class_parameters

    env, _ = ippo.make_env(config)
    period = 1 / env.env_config.policy_frequency
    out = {}
    for i, model in enumerate(MODELS[:4]):
        net = jax.tree.map(lambda x, i=i: x[i], network_params)
        record, _ = evaluation.highway_env_rollouts(
            dataclasses.replace(config, traffic=model), net, episodes, seed,
            after_reset=None if randomize else use_class_parameters,
        )  # fmt: skip
        summary = metrics.summarize(record, period)
        names = ("completion_rate", "collision_rate", "off_road_rate", "mean_speed")
        out[model] = {k: float(summary[k]) for k in names}
        out[model]["episodes"] = episodes
        print(f"highway-env, {model}: " + ", ".join(f"{k} {v:.3f}" for k, v in out[model].items()))
    return out


def compare_with_highway_env(hw: dict, results: dict, episodes: int) -> str:
    """Markdown table: each pure-class ego in highway-env and in jaxhighway (the
    diagonal cell), with 95% intervals of the collision rate."""
    lines = ["| trained and tested against | simulator | episodes | collision rate (95% CI) "
             "| completion rate | mean speed [m/s] |", "|---|---|---:|---:|---:|---:|"]  # fmt: skip
    for i, model in enumerate(MODELS[:4]):
        cell = cell_of(results, i, i)
        for name, r, n in (("highway-env", hw[model], hw[model]["episodes"]),
                           ("jaxhighway", cell, episodes)):  # fmt: skip
            lo, hi = intervals.wilson(r["collision_rate"], int(n))
            lines.append(f"| {model} | {name} | {int(n)} | {r['collision_rate']:.1%} "
                         f"({lo:.0%}-{hi:.0%}) | {r['completion_rate']:.1%} | "
                         f"{r['mean_speed']:.2f} |")  # fmt: skip
    return "\n".join(lines)


def tables(results: dict) -> str:
    """Markdown train x test tables of the main metrics."""
    short = [m.removesuffix("Vehicle") for m in MODELS]
    rows = [
        ("completion rate", lambda r: r["completion_rate"], "{:.1%}"),
        ("collision rate", lambda r: r["collision_rate"], "{:.1%}"),
        ("off-road rate", lambda r: r["off_road_rate"], "{:.1%}"),
        ("front collisions (of crashes)", lambda r: r["collision_types"][0], "{:.0%}"),
        ("rear collisions (of crashes)", lambda r: r["collision_types"][1], "{:.0%}"),
        ("side collisions (of crashes)", lambda r: r["collision_types"][2], "{:.0%}"),
        ("mean speed [m/s]", lambda r: r["mean_speed"], "{:.2f}"),
        ("mean |acceleration| [m/s2]", lambda r: r["mean_abs_acceleration"], "{:.3f}"),
        ("steps with |a| >= 1.23 m/s2", lambda r: sum(r["acceleration_histogram"][2:]), "{:.1%}"),
        ("mean time headway [s]", lambda r: r["time_headway"]["mean"], "{:.2f}"),
        (
            "steps with TTC < 2 s",
            lambda r: (
                sum(r["time_to_collision"]["histogram"][:2])
                * r["time_to_collision"]["fraction_of_steps"]
            ),
            "{:.1%}",
        ),  # fmt: skip
        ("density [vehicles/km]", lambda r: r["density"], "{:.1f}"),
        ("return", lambda r: r["return"], "{:.2f}"),
    ]
    out = []
    for title, get, fmt in rows:
        out += [f"**{title}** (rows: trained against; columns: tested against)", "",
                "| trained \\ tested | " + " | ".join(short) + " |",
                "|---|" + "---:|" * len(short)]  # fmt: skip
        for i, name in enumerate(short):
            cells = [fmt.format(get(cell_of(results, i, j))) for j in range(len(MODELS))]
            out.append(f"| {name} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


def cell_of(results: dict, i: int, j: int) -> dict:
    """The metrics of (train i, test j) from the nested [train][test] lists."""
    return jax.tree.map(lambda x: x[i][j], results, is_leaf=lambda x: isinstance(x, list))


def heatmaps(path: Path, results: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    short = [m.removesuffix("Vehicle") for m in MODELS]
    panels = [("completion rate", np.array(results["completion_rate"])),
              ("collision rate", np.array(results["collision_rate"])),
              ("mean speed [m/s]", np.array(results["mean_speed"])),
              ("mean |acceleration| [m/s2]", np.array(results["mean_abs_acceleration"])),
              ("mean time headway [s]", np.array(results["time_headway"]["mean"])),
              ("return", np.array(results["return"]))]  # fmt: skip
    fig, axes = plt.subplots(2, 3, figsize=(15, 9))
    for ax, (title, grid) in zip(axes.ravel(), panels, strict=True):
        im = ax.imshow(grid, cmap="viridis")
        ax.set(title=title, xticks=range(len(short)), yticks=range(len(short)),
               xticklabels=short, yticklabels=short, xlabel="tested against",
               ylabel="trained against")  # fmt: skip
        ax.tick_params(axis="x", labelrotation=30)
        for (i, j), v in np.ndenumerate(grid):
            ax.text(j, i, f"{v:.2f}", ha="center", va="center", color="w", fontsize=8)
        fig.colorbar(im, ax=ax, shrink=0.8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main():
    t_start = time.perf_counter()
    args = tyro.cli(Args)
    num_devices = parallel.use_devices(args.num_devices, args.num_envs)
    if args.traffic != "mixture":
        sys.exit("cross_evaluate.py: --traffic must stay 'mixture' (every model is a param)")
    fields = {f.name: getattr(args, f.name) for f in dataclasses.fields(ippo.Config)}
    config = ippo.Config(**fields)
    run_dir = Path(args.run_dir or f"runs/cross_evaluate_{args.env_id}__{args.seed}__"
                                   f"{int(time.time())}")  # fmt: skip
    run_dir.mkdir(parents=True, exist_ok=True)
    _, env_params = ippo.make_env(config)
    network_params, timing = train_all(config, env_params, args.randomize_behavior, num_devices)
    timing["num_devices"] = num_devices
    t0 = time.perf_counter()
    results = cross_evaluate(config, env_params, network_params, args.eval_episodes,
                             args.eval_seed, args.randomize_behavior)  # fmt: skip
    timing["eval_s"] = round(time.perf_counter() - t0, 1)
    out = {"models": list(MODELS), "env_id": args.env_id, "timing": timing,
           "randomize_behavior": args.randomize_behavior,
           "eval_episodes": args.eval_episodes, "results": results,
           "config": dataclasses.asdict(config)}  # fmt: skip
    if args.highway_env_episodes > 0:
        t0 = time.perf_counter()
        out["highway_env"] = highway_env_check(
            config, network_params, args.highway_env_episodes, args.eval_seed,
            args.randomize_behavior,
        )  # fmt: skip
        timing["highway_env_s"] = round(time.perf_counter() - t0, 1)
    timing["total_s"] = round(time.perf_counter() - t_start, 1)
    (run_dir / "cross_evaluation.json").write_text(json.dumps(out, indent=2))
    md = tables(results)
    if "highway_env" in out:
        md += "\n**the same egos in highway-env**\n\n" + compare_with_highway_env(
            out["highway_env"], results, args.eval_episodes
        )
    (run_dir / "tables.md").write_text(md + "\n")
    heatmaps(run_dir / "heatmaps.png", results)
    print(md)
    print(f"timing: {timing}; wrote {run_dir}")


if __name__ == "__main__":
    main()
