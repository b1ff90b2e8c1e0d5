"""Env-step throughput of jaxhighway, with highway-env and EnvPool as peers.

For every env setup and every ``num_envs`` it builds one jitted function: a
``jax.lax.scan`` of T steps over ``jax.vmap``-ed envs. Each step draws random
discrete actions and calls ``env.step_auto_reset``. The reset branch runs every
step for every env, so auto-reset is always part of the cost. The compile time
(AOT ``lower().compile()``) and the first run are measured separately from the
timed runs. The reported rate is the median over ``--repeats`` timed runs of
``num_envs * T / wall``. One env-step is one step of one environment. In the
multi-agent setup that step moves all 3 controlled vehicles, the same as one
``env.step`` call in highway-env.

In the same run it measures the peers (see ``bench/peers.py``): highway-env
1.12.1, with a few dozen ``env.step`` calls per setup (random actions, resets
included), and EnvPool's C++ highway port with 1024 envs and 2 threads, twice
where it has the task: the EnvPool in the project venv (1.2.5: Highway-v0 and
HighwayFast-v0 only) in this process, and the EnvPool 1.2.7 of the side venv
``bench/.venv-envpool127`` (Python 3.12; it also has Merge-v0, Roundabout-v0,
Exit-v0, ...) as a subprocess running ``bench/envpool_side.py``. It then prints
the jaxhighway/peer ratios at 1024 envs. The targets for highway-v0 are at least
1000x highway-env and at least 2x EnvPool.

The setups are the rows of ``ENV_CASES``; without ``--cases`` the three highway
ones run (highway-v0, highway-fast-v0, multi-agent), ``--cases merge-v0`` (or
merge-v1, roundabout-v0, roundabout-v1, exit-v0) picks a road-network scenario.

    python bench/env_throughput.py                      # full run, < ~10 min on 2 CPU cores
    python bench/env_throughput.py --out bench/results/env_throughput
    python bench/env_throughput.py --num-envs 1 64 --steps 5 --repeats 1 --skip-peers
    python bench/env_throughput.py --cases highway-v0 --num-envs 1024
    python bench/env_throughput.py --cases merge-v0 --num-envs 1 64 1024 4096 \
        --out bench/results/env_throughput_merge
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp

_BENCH_DIR = Path(__file__).resolve().parent
sys.path.insert(0, str(_BENCH_DIR.parent))  # jaxhighway from the repo checkout
sys.path.insert(0, str(_BENCH_DIR))  # bench/peers.py

from accelerator import (  # noqa: E402
    ACCELERATOR_NUM_ENVS,
    accelerator_steps,
    memory_report,
    tree_mib,
)
from peers import (  # noqa: E402
    MULTI_AGENT_CONFIG,
    envpool_available,
    envpool_steps_per_sec,
    highway_env_steps_per_sec,
)
from throughput_report import hardware_info, hardware_line, load_avg, tables  # noqa: E402

from jaxhighway.observation_config import GRAYSCALE_EXAMPLE  # noqa: E402

# Default scan length T per num_envs when a case gives none (highway-v0's, the slowest
# case so far, so that a new case's runs are short rather than long).
_FALLBACK_STEPS = {1: 1000, 64: 96, 1024: 6, 4096: 2}


def _case(
    env_id: str,
    *,
    label: str | None = None,
    config: dict[str, Any] | None = None,
    envpool_task: str | None = None,
    envpool_side_task: str | None = None,
    highway_env_steps: int = 30,
    steps: dict[int, int] | None = None,
    default: bool = False,
) -> dict[str, Any]:
    """One benchmarked setup.

    Args:
        env_id: jaxhighway and highway-env id (``jaxhighway.make`` / ``gym.make``).
        label: name in the tables (default: ``env_id``).
        config: highway-env config overrides for both, ``None`` for the defaults.
        envpool_task: EnvPool task id for the EnvPool in the project venv (1.2.5),
            ``None``: not measured there.
        envpool_side_task: EnvPool task id for the EnvPool in the side venv
            (``--envpool-side-python``, 1.2.7), ``None``: not measured there.
        highway_env_steps: highway-env ``env.step`` calls per repeat (0: a setup highway-env
            has not, not measured there).
        steps: default scan length T per num_envs (see ``default_steps``).
        default: measured when ``--cases`` is not given.
    """
    return {
        "env_id": env_id,
        "label": label or env_id,
        "config": config,
        "envpool_task": envpool_task,
        "envpool_side_task": envpool_side_task,
        "highway_env_steps": highway_env_steps,
        "steps": dict(steps or _FALLBACK_STEPS),
        "default": default,
    }


# Benchmarked setups: name -> _case(...). A new jaxhighway scenario is one line here
# (then tune highway_env_steps and steps as for merge-v0 below).
#
# Default scan length T (``steps``) per num_envs. A timed run is num_envs * T env-steps.
# The values aim at about 2-4 s per timed run on the 2-core dev CPU when it is quiet.
# The highway ones come from probe rates measured there under heavy load (env-steps/s at
# num_envs = 1 / 64 / 1024 / 4096): highway-v0 ~390 / 1.4k / 2.0k / 0.7k,
# highway-fast-v0 ~2.8k / 8.6k / 12k / 3.8k and multi-agent ~2.1k / 4.6k / 5.6k / 2.2k.
# merge-v0's come from single short runs under heavy load (load average 2.3-2.8):
# ~1.5k / 3.2k / 5.2k / - (4096 not probed; T as for a rate like 1024's). highway-env
# merge-v0 ran at ~30-40 env.step/s there. A num_envs that is not in a case's table gets
# T = round(steps[1024] * 1024 / num_envs), clipped to [2, steps[1]] (``default_steps``).
# Override all of them with --steps.
EQUAL_MIXTURE = {"IDMVehicle": 1, "LinearVehicle": 1, "AggressiveVehicle": 1, "DefensiveVehicle": 1}
MERGE_TUNING = {"highway_env_steps": 100, "steps": {1: 4000, 64: 128, 1024: 16, 4096: 4}}
ENV_CASES: dict[str, dict[str, Any]] = {
    "highway-v0": _case(
        "highway-v0",
        envpool_task="Highway-v0",
        envpool_side_task="Highway-v0",
        highway_env_steps=30,
        steps={1: 1000, 64: 96, 1024: 6, 4096: 2},
        default=True,
    ),
    "highway-fast-v0": _case(
        "highway-fast-v0",
        envpool_task="HighwayFast-v0",
        envpool_side_task="HighwayFast-v0",
        highway_env_steps=150,
        steps={1: 5000, 64: 512, 1024: 32, 4096: 6},
        default=True,
    ),
    "multi-agent": _case(
        "highway-v0",
        label="highway-v0 multi-agent (3 controlled, 10 vehicles)",
        config=MULTI_AGENT_CONFIG,
        highway_env_steps=30,
        steps={1: 4000, 64: 256, 1024: 16, 4096: 3},
        default=True,
    ),
    "merge-v0": _case("merge-v0", envpool_side_task="Merge-v0", **MERGE_TUNING),
    "merge-v1": _case("merge-v1", envpool_side_task="Merge-v1", **MERGE_TUNING),
    "roundabout-v0": _case("roundabout-v0", envpool_side_task="Roundabout-v0", **MERGE_TUNING),
    "roundabout-v1": _case("roundabout-v1", envpool_side_task="Roundabout-v1", **MERGE_TUNING),
    "exit-v0": _case("exit-v0", envpool_side_task="Exit-v0", **MERGE_TUNING),
    "two-way-v0": _case("two-way-v0", envpool_side_task="TwoWay-v0", **MERGE_TUNING),
    "u-turn-v0": _case("u-turn-v0", envpool_side_task="UTurn-v0", **MERGE_TUNING),
    "u-turn-v1": _case("u-turn-v1", envpool_side_task="UTurn-v1", **MERGE_TUNING),
    "merge-generic-v0": _case(
        "merge-generic-v0", envpool_side_task="MergeGeneric-v0", **MERGE_TUNING
    ),
    "roundabout-generic-v0": _case(
        "roundabout-generic-v0", envpool_side_task="RoundaboutGeneric-v0", **MERGE_TUNING
    ),
    "highway-fast-v0-ttc": _case(
        "highway-fast-v0",
        label="highway-fast-v0, TimeToCollision observation",
        config={"observation": {"type": "TimeToCollision"}},
        highway_env_steps=100,
        steps={1: 5000, 64: 512, 1024: 32, 4096: 6},
    ),
    "highway-fast-v0-grayscale": _case(
        "highway-fast-v0",
        label="highway-fast-v0, GrayscaleObservation (4 x 128 x 64)",
        config={"observation": dict(GRAYSCALE_EXAMPLE)},
        highway_env_steps=100,
        steps={1: 1000, 64: 64, 1024: 4, 4096: 1},
    ),
    # Observation and action types on road networks (no EnvPool peer offers them).
    "roundabout-v0-occupancy": _case(
        "roundabout-v0",
        label="roundabout-v0, OccupancyGrid observation",
        config={"observation": {"type": "OccupancyGrid"}},
        **MERGE_TUNING,
    ),
    "exit-v0-continuous": _case(
        "exit-v0",
        label="exit-v0, ContinuousAction",
        config={"action": {"type": "ContinuousAction"}},
        **MERGE_TUNING,
    ),
    "exit-v0-dynamical": _case(
        "exit-v0",
        label="exit-v0, ContinuousAction dynamical (BicycleVehicle)",
        config={"action": {"type": "ContinuousAction", "dynamical": True}},
        **MERGE_TUNING,
    ),
    # The behaviour-row path (jaxhighway.behaviors) that any class but IDMVehicle takes:
    # each class and the equal mixture on highway-fast-v0, two classes on the networks.
    **{
        f"highway-fast-v0-{name.removesuffix('Vehicle').lower()}": _case(
            "highway-fast-v0",
            label=f"highway-fast-v0, {name} traffic",
            config={"other_vehicles_type": f"highway_env.vehicle.behavior.{name}"},
            highway_env_steps=150,
            steps={1: 5000, 64: 512, 1024: 32, 4096: 6},
        )
        for name in ("LinearVehicle", "AggressiveVehicle", "DefensiveVehicle")
    },
    "highway-fast-v0-mixture": _case(
        "highway-fast-v0",
        label="highway-fast-v0, mixture of the four classes (jaxhighway only)",
        config={"other_vehicles_mixture": EQUAL_MIXTURE},
        highway_env_steps=0,
        steps={1: 5000, 64: 512, 1024: 32, 4096: 6},
    ),
    **{
        f"{env_id}-linear": _case(
            env_id,
            label=f"{env_id}, LinearVehicle traffic",
            config={"other_vehicles_type": "highway_env.vehicle.behavior.LinearVehicle"},
            **MERGE_TUNING,
        )
        for env_id in ("merge-v0", "roundabout-v0", "exit-v0")
    },
}
CASE_LABELS = {name: spec["label"] for name, spec in ENV_CASES.items()}
DEFAULT_CASES = [name for name, spec in ENV_CASES.items() if spec["default"]]
DEFAULT_NUM_ENVS = (1, 64, 1024, 4096)
RATIO_NUM_ENVS = 1024
TARGETS = {"highway_env": 1000.0, "envpool": 2.0}  # highway-v0 at 1024 envs
DEFAULT_STEPS: dict[str, dict[int, int]] = {name: spec["steps"] for name, spec in ENV_CASES.items()}
_MIN_STEPS = 2

# The side venv with another EnvPool release (see bench/envpool_side.py).
ENVPOOL_SIDE_PYTHON = _BENCH_DIR / ".venv-envpool127" / "bin" / "python"
ENVPOOL_SIDE_SCRIPT = _BENCH_DIR / "envpool_side.py"


def default_steps(case: str, num_envs: int) -> int:
    """Default scan length T for ``case`` at ``num_envs`` (see ``DEFAULT_STEPS``)."""
    table = DEFAULT_STEPS[case]
    if num_envs in table:
        return table[num_envs]
    return max(_MIN_STEPS, min(table[1], round(table[1024] * 1024 / num_envs)))


# ---------------------------------------------------------------------- hardware


# ------------------------------------------------------------------- jaxhighway


def reset_batch(env, params, num_envs: int, seed: int):
    """``(obs, state)`` of ``num_envs`` freshly reset envs (jitted, vmapped reset)."""
    reset = jax.vmap(env.reset_env, in_axes=(0, None))
    keys = jax.random.split(jax.random.key(seed), num_envs)
    return jax.block_until_ready(jax.jit(reset)(keys, params))


def initial_carry(obs, state, num_envs: int, seed: int):
    """Scan carry for the first ``num_envs`` of a batch made by ``reset_batch``.

    The leaves are copied so that donating the carry leaves the batch intact.
    """
    obs, state = jax.tree.map(lambda x: jnp.array(x[:num_envs], copy=True), (obs, state))
    stats = {"reward_sum": jnp.zeros((), jnp.float32), "episodes": jnp.zeros((), jnp.int32)}
    return jax.random.key(seed + 1), state, obs, stats


def build_rollout(env, num_envs: int, num_steps: int, chunk_envs: int = 0):
    """``rollout(carry, params)``: one ``lax.scan`` of ``num_steps`` steps.

    Each step draws random actions and steps the ``num_envs`` vmapped envs
    with ``step_auto_reset``. The carry is ``(key, state, obs, stats)``. It
    holds the last observation, so the observation is computed every step as
    the peers do. ``stats`` holds the summed reward and the number of finished
    episodes. ``params`` is an argument, not a compile-time constant, as in
    training code.
    """
    import jaxhighway.cpu

    action_shape = (num_envs, *env.action_shape)
    vmapped = jax.vmap(env.step_auto_reset, in_axes=(0, 0, 0, None))

    def step(keys, state, actions, params):
        if chunk_envs < 1:
            return vmapped(keys, state, actions, params)
        return jaxhighway.cpu.chunked(lambda k, s, a: vmapped(k, s, a, params), chunk_envs)(
            keys, state, actions
        )

    def rollout(carry, params):
        def body(carry, _):
            key, state, _, stats = carry
            key, key_action, key_step = jax.random.split(key, 3)
            if env.env_config.action_type == "ContinuousAction":  # uniform in [-1, 1]
                actions = jax.random.uniform(key_action, action_shape, minval=-1, maxval=1)
            else:
                actions = jax.random.randint(key_action, action_shape, 0, env.num_actions)
            obs, state, reward, _, _, info = step(
                jax.random.split(key_step, num_envs), state, actions, params
            )
            stats = {
                "reward_sum": stats["reward_sum"] + jnp.sum(reward).astype(jnp.float32),
                "episodes": stats["episodes"] + jnp.sum(info["done"]).astype(jnp.int32),
            }
            return (key, state, obs, stats), None

        carry, _ = jax.lax.scan(body, carry, None, length=num_steps)
        return carry

    return rollout


def shard_rollout(rollout, num_devices: int):
    """``rollout`` run by each of ``num_devices`` CPU devices on its share of the envs.

    ``jax.shard_map`` splits the state and observations along the env axis; every
    device gets its own action key and its own stats (summed by ``total_stats``).
    """
    from jax.sharding import PartitionSpec as P

    import jaxhighway.cpu

    envs = P(jaxhighway.cpu.ENV_AXIS)

    def local(carry, params):
        key, state, obs, stats = carry
        stats = jax.tree.map(lambda x: x[0], stats)
        key, state, obs, stats = rollout((key[0], state, obs, stats), params)
        return key[None], state, obs, jax.tree.map(lambda x: x[None], stats)

    return jax.shard_map(
        local,
        mesh=jaxhighway.cpu.env_mesh(jax.devices()[:num_devices]),
        in_specs=(envs, P()),
        out_specs=envs,
        check_vma=False,
    )


def shard_carry(carry, num_devices: int):
    """A rollout carry with one action key and one stats entry per device."""
    key, state, obs, stats = carry
    keys = jax.random.split(key, num_devices)
    stats = jax.tree.map(lambda x: jnp.broadcast_to(x, (num_devices, *x.shape)), stats)
    return keys, state, obs, stats


def total_stats(carry) -> dict[str, int]:
    return {k: int(jnp.sum(v)) for k, v in carry[3].items()}


def bench_jaxhighway(
    env, params, batch, case: str, num_envs: int, num_steps: int, args, log
) -> dict[str, Any]:
    """Compiles and times one (setup, num_envs, T) combination.

    ``batch`` is ``reset_batch``'s output for at least ``num_envs`` envs. With more than
    one CPU device and ``num_envs`` divisible by their number, the envs are split
    across the devices (see ``jaxhighway.cpu``).
    """
    devices = args.cpu_devices if num_envs % args.cpu_devices == 0 else 1
    carry = initial_carry(*batch, num_envs, args.seed)
    rollout = build_rollout(env, num_envs // devices, num_steps, args.chunk_envs)
    carry = shard_carry(carry, devices)
    rollout = shard_rollout(rollout, devices)
    state_mib = tree_mib(carry)  # before the first call donates it

    t0 = time.perf_counter()
    compiled = (
        jax.jit(rollout, donate_argnums=0, compiler_options=args.compiler_options)
        .lower(carry, params)
        .compile()
    )
    compile_s = time.perf_counter() - t0

    first_run_s = []
    for _ in range(args.warmup):
        t0 = time.perf_counter()
        carry = jax.block_until_ready(compiled(carry, params))
        first_run_s.append(time.perf_counter() - t0)

    episodes_before = total_stats(carry)["episodes"]
    env_steps = num_envs * num_steps
    walls = []
    for r in range(args.repeats):
        t0 = time.perf_counter()
        carry = jax.block_until_ready(compiled(carry, params))
        walls.append(time.perf_counter() - t0)
        log(
            f"      run {r + 1}/{args.repeats}: {walls[-1]:.3f} s "
            f"({env_steps / walls[-1]:,.0f} env-steps/s)"
        )
    episodes = total_stats(carry)["episodes"] - episodes_before
    memory = memory_report(compiled, state_mib)
    rates = [env_steps / w for w in walls]
    return {
        "env": case,
        "env_id": ENV_CASES[case]["env_id"],
        "num_envs": num_envs,
        "steps": num_steps,
        "env_steps_per_run": env_steps,
        "num_agents": env.num_agents,
        "compile_s": compile_s,
        "first_run_s": first_run_s,
        "walls_s": walls,
        "wall_s": statistics.median(walls),
        "env_steps_per_s": statistics.median(rates),
        "env_steps_per_s_min": min(rates),
        "env_steps_per_s_max": max(rates),
        "episodes_finished_in_timed_runs": episodes,
        "repeats": args.repeats,
        "memory": memory,
    }


# ------------------------------------------------------------------------ peers


def envpool_side_steps_per_sec(
    python: str,
    task: str,
    num_envs: int,
    num_threads: int,
    num_steps: int,
    seed: int,
    repeats: int,
) -> dict[str, Any]:
    """``bench/envpool_side.py`` run by ``python`` (the side venv's EnvPool): its JSON.

    Raises:
        RuntimeError: the script failed (its stderr's tail in the message).
    """
    import subprocess

    cmd = [
        str(python), str(ENVPOOL_SIDE_SCRIPT), "--task", task, "--num-envs", str(num_envs),
        "--threads", str(num_threads), "--steps", str(num_steps), "--seed", str(seed),
        "--repeats", str(repeats),
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True)
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0 or not lines:
        tail = " | ".join(proc.stderr.strip().splitlines()[-3:])
        raise RuntimeError(f"{' '.join(cmd)} exited with {proc.returncode}: {tail}")
    return json.loads(lines[-1])


def _envpool_side_version(python: str) -> str | None:
    """The EnvPool version of the side venv, ``None`` when it has none."""
    import subprocess

    if not Path(python).exists():
        return None
    proc = subprocess.run(
        [str(python), "-c", "import envpool; print(envpool.__version__)"],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        return None
    return proc.stdout.strip() or None


def bench_peers(cases: list[str], args, log, side_version: str | None) -> list[dict[str, Any]]:
    """highway-env for every selected setup; EnvPool (project venv, side venv) where it has
    a port. ``side_version``: the side venv's EnvPool version (``None``: none there)."""
    peers = []
    for case in cases:
        spec = ENV_CASES[case]
        if spec["highway_env_steps"] == 0:
            log(f"  highway-env {CASE_LABELS[case]}: no highway-env counterpart, skipped")
            continue
        steps = args.highway_env_steps or spec["highway_env_steps"]
        log(f"  highway-env {CASE_LABELS[case]}: {steps} env.step calls x {args.repeats}")
        t0 = time.perf_counter()
        result = highway_env_steps_per_sec(
            spec["env_id"], spec["config"], steps, args.seed, args.repeats
        )
        log(
            f"    -> {result['env_steps_per_s']:,.1f} env-steps/s "
            f"({time.perf_counter() - t0:.1f} s)"
        )
        peers.append({"simulator": "highway-env", "env": case, "setup": "1 env", **result})
    setup = f"{args.envpool_num_envs} envs, {args.envpool_threads} threads"
    for case in cases:
        task = ENV_CASES[case]["envpool_task"]
        if task is None:
            continue
        if not envpool_available():
            log(f"  envpool {task}: not installed (pip install envpool)")
            peers.append(
                {
                    "simulator": "envpool",
                    "env": case,
                    "task": task,
                    "setup": setup,
                    "env_steps_per_s": None,
                }
            )
            continue
        log(f"  envpool {task} ({setup}): {args.envpool_steps} batched steps x {args.repeats}")
        t0 = time.perf_counter()
        result = envpool_steps_per_sec(
            task,
            args.envpool_num_envs,
            args.envpool_threads,
            args.envpool_steps,
            args.seed,
            args.repeats,
        )
        log(
            f"    -> {result['env_steps_per_s']:,.1f} env-steps/s "
            f"({time.perf_counter() - t0:.1f} s)"
        )
        peers.append({"simulator": "envpool", "env": case, "task": task, "setup": setup, **result})
    python = args.envpool_side_python  # '': skip the side venv's EnvPool
    side_cases = [c for c in cases if python and ENV_CASES[c]["envpool_side_task"] is not None]
    for case in side_cases:
        task = ENV_CASES[case]["envpool_side_task"]
        row = {"simulator": "envpool-side", "env": case, "task": task, "setup": setup}
        if side_version is None:
            reason = f"no envpool in {python}"
            log(f"  envpool (side venv) {task}: {reason} (see bench/envpool_side.py)")
            peers.append({**row, "env_steps_per_s": None, "error": reason})
            continue
        log(
            f"  envpool {side_version} (side venv) {task} ({setup}): "
            f"{args.envpool_steps} batched steps x {args.repeats}"
        )
        t0 = time.perf_counter()
        try:
            result = envpool_side_steps_per_sec(
                python,
                task,
                args.envpool_num_envs,
                args.envpool_threads,
                args.envpool_steps,
                args.seed,
                args.repeats,
            )
        except RuntimeError as err:
            log(f"    -> failed: {err}")
            peers.append({**row, "env_steps_per_s": None, "error": str(err)})
            continue
        log(
            f"    -> {result['env_steps_per_s']:,.1f} env-steps/s, "
            f"{result['episodes_finished']} episodes finished "
            f"({time.perf_counter() - t0:.1f} s with start-up)"
        )
        peers.append({**row, **result, "python_executable": str(python)})
    return peers


def compute_ratios(results, peers) -> list[dict[str, Any]]:
    """jaxhighway / peer at ``RATIO_NUM_ENVS`` envs, for each measured pair."""
    ratios = []
    for r in results:
        if r["num_envs"] != RATIO_NUM_ENVS:
            continue
        for p in peers:
            if p["env"] != r["env"] or p["env_steps_per_s"] is None:
                continue
            key = "highway_env" if p["simulator"] == "highway-env" else "envpool"
            target = TARGETS[key] if r["env"] == "highway-v0" else None
            ratio = r["env_steps_per_s"] / p["env_steps_per_s"]
            ratios.append(
                {
                    "env": r["env"],
                    "num_envs": r["num_envs"],
                    "peer": p["simulator"],
                    "peer_version": p.get("envpool_version"),
                    "peer_setup": p["setup"],
                    "jaxhighway_env_steps_per_s": r["env_steps_per_s"],
                    "peer_env_steps_per_s": p["env_steps_per_s"],
                    "ratio": ratio,
                    "target": target,
                    "meets_target": None if target is None else ratio >= target,
                }
            )
    return ratios


# ----------------------------------------------------------------------- output


def _out_paths(out: str) -> tuple[Path, Path]:
    stem = Path(out)
    if stem.suffix in (".json", ".md"):
        stem = stem.with_suffix("")
    return stem.with_suffix(".json"), stem.with_suffix(".md")


# ------------------------------------------------------------------------- main


def _repo_relative(path: str) -> str | None:
    """``path`` relative to the repo root where it lies in it (``None`` for '')."""
    if not path:
        return None
    try:
        return str(Path(path).absolute().relative_to(_BENCH_DIR.parent))
    except ValueError:
        return path


def _cpu_only() -> bool:
    """Whether JAX will run on the CPU (decided without starting a backend)."""
    import importlib.util

    platforms = os.environ.get("JAX_PLATFORMS", "")
    if platforms:
        return platforms.split(",")[0] == "cpu"
    plugins = ("jax_cuda12_plugin", "jax_cuda13_plugin", "jax_rocm60_plugin", "libtpu")
    return not any(importlib.util.find_spec(m) for m in plugins)


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "--num-envs",
        type=int,
        nargs="+",
        default=None,
        help=f"numbers of parallel envs (default: {' '.join(map(str, DEFAULT_NUM_ENVS))} on "
        f"the CPU, {' '.join(map(str, ACCELERATOR_NUM_ENVS))} on the accelerator path)",
    )
    parser.add_argument(
        "--steps",
        type=int,
        default=None,
        help="scan length T for every run (default: per env and num_envs, "
        "aiming at a few seconds a run; see DEFAULT_STEPS, and "
        "accelerator.ACCELERATOR_STEPS on the accelerator path)",
    )
    parser.add_argument(
        "--accelerator-path",
        action="store_true",
        help="measure as on a GPU (the default off the CPU backend): one device, envs not "
        "chunked, no CPU compiler options, memory reported (bench/accelerator.py); on "
        "the CPU it checks that path, with small --num-envs and --steps",
    )
    parser.add_argument(
        "--repeats",
        type=int,
        default=3,
        help="timed runs per measurement (median reported); also used for the peers",
    )
    parser.add_argument(
        "--warmup", type=int, default=1, help="untimed runs after compiling, before the timed runs"
    )
    parser.add_argument(
        "--cases",
        "--envs",
        dest="envs",
        nargs="+",
        choices=list(ENV_CASES),
        default=list(DEFAULT_CASES),
        help="setups to measure (ENV_CASES)",
    )
    parser.add_argument(
        "--skip-peers", action="store_true", help="do not measure highway-env and EnvPool"
    )
    parser.add_argument(
        "--highway-env-steps",
        type=int,
        default=None,
        help="env.step calls per repeat for highway-env (default: per setup, ENV_CASES: 30 "
        "for highway-v0 and multi-agent, 150 for highway-fast-v0, 100 for merge-v0/v1)",
    )
    parser.add_argument("--envpool-num-envs", type=int, default=1024)
    parser.add_argument("--envpool-threads", type=int, default=2)
    parser.add_argument(
        "--envpool-steps",
        type=int,
        default=50,
        help="batched step calls per repeat for EnvPool (both venvs)",
    )
    parser.add_argument(
        "--envpool-side-python",
        default=str(ENVPOOL_SIDE_PYTHON),
        help="python of the side venv whose EnvPool runs bench/envpool_side.py for the "
        "setups with an envpool_side_task; '' to skip it",
    )
    parser.add_argument(
        "--cpu-devices",
        type=int,
        default=None,
        help="XLA host devices the envs are split across (jaxhighway.cpu.use_cpu_cores; "
        "default: one per usable core on the CPU backend, 1 elsewhere)",
    )
    parser.add_argument(
        "--chunk-envs",
        type=int,
        default=64,
        help="each device steps its envs in sequential chunks of this many "
        "(jaxhighway.cpu.chunked); 0: all at once",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--out",
        default=None,
        help="write <out>.json and <out>.md, e.g. bench/results/env_throughput",
    )
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.warmup < 0 or (args.steps is not None and args.steps < 1):
        parser.error("--repeats and --steps must be >= 1, --warmup >= 0")
    if args.num_envs is not None and any(n < 1 for n in args.num_envs):
        parser.error("--num-envs must be >= 1")
    if args.chunk_envs < 0 or (args.cpu_devices is not None and args.cpu_devices < 1):
        parser.error("--chunk-envs must be >= 0 and --cpu-devices >= 1")
    return args


def main(argv=None) -> dict[str, Any]:
    args = parse_args(argv)
    import jaxhighway.cpu

    args.path = "accelerator" if args.accelerator_path or not _cpu_only() else "cpu"
    if args.path == "accelerator":
        # The whole batch on one device in one piece, compiled with XLA's defaults.
        args.cpu_devices, args.chunk_envs, args.compiler_options = 1, 0, None
        args.num_envs = args.num_envs or list(ACCELERATOR_NUM_ENVS)
    else:
        if args.cpu_devices is None:
            args.cpu_devices = jaxhighway.cpu.usable_cores()
        jaxhighway.cpu.use_cpu_cores(args.cpu_devices)
        args.compiler_options = jaxhighway.compiler_options()
        args.num_envs = args.num_envs or list(DEFAULT_NUM_ENVS)
    if args.cpu_devices > len(jax.devices()):
        raise SystemExit(f"--cpu-devices {args.cpu_devices}: only {len(jax.devices())} devices")
    t_start = time.perf_counter()

    def log(msg: str) -> None:
        print(f"[{time.perf_counter() - t_start:6.1f}s] {msg}", flush=True)

    hw = hardware_info()
    log(f"hardware: {hardware_line(hw)}")
    if args.repeats < 3:
        log(f"note: --repeats {args.repeats} < 3; the medians are not robust")

    combos = [(c, n) for c in args.envs for n in args.num_envs]
    results = []
    reset_s = {}
    log(
        f"jaxhighway: {len(combos)} measurements, {args.warmup} untimed + "
        f"{args.repeats} timed runs each"
    )
    i = 0
    for case in args.envs:
        spec = ENV_CASES[case]
        env, params = jaxhighway.make(spec["env_id"], config=spec["config"])
        t0 = time.perf_counter()
        batch = reset_batch(env, params, max(args.num_envs), args.seed)
        reset_s[case] = time.perf_counter() - t0
        log(
            f"{CASE_LABELS[case]}: reset {max(args.num_envs)} envs (compile included) "
            f"in {reset_s[case]:.1f} s"
        )
        for num_envs in args.num_envs:
            i += 1
            steps = args.steps or (
                accelerator_steps(num_envs)
                if args.path == "accelerator"
                else default_steps(case, num_envs)
            )
            log(
                f"[{i}/{len(combos)}] {CASE_LABELS[case]}, num_envs={num_envs}, T={steps} "
                f"({num_envs * steps:,} env-steps/run)"
            )
            r = bench_jaxhighway(env, params, batch, case, num_envs, steps, args, log)
            first = ", ".join(f"{s:.2f}" for s in r["first_run_s"]) or "-"
            log(
                f"    compile {r['compile_s']:.1f} s, first run {first} s -> median "
                f"{r['env_steps_per_s']:,.1f} env-steps/s "
                f"({r['episodes_finished_in_timed_runs']} episodes finished)"
            )
            results.append(r)
            if args.out:  # so far, in case the run is cut short (a device's time limit)
                _write(_report(hw, args, results, reset_s, [], None, [], t_start), args.out)
        del batch

    peers = []
    side = {"python": _repo_relative(args.envpool_side_python), "envpool_version": None}
    if not args.skip_peers:
        log("peers:")
        if side["python"] and any(ENV_CASES[c]["envpool_side_task"] for c in args.envs):
            side["envpool_version"] = _envpool_side_version(args.envpool_side_python)
        peers = bench_peers(args.envs, args, log, side["envpool_version"])
    ratios = compute_ratios(results, peers)

    report = _report(hw, args, results, reset_s, peers, side, ratios, t_start)
    md = tables(report, CASE_LABELS, RATIO_NUM_ENVS)
    print()
    print(md, end="", flush=True)
    if args.out:
        json_path, md_path = _write(report, args.out)
        log(f"wrote {json_path} and {md_path}")
    return report


def _report(hw, args, results, reset_s, peers, side, ratios, t_start) -> dict[str, Any]:
    hw["load_avg_end"] = load_avg()
    return {
        "hardware": hw,
        "args": vars(args),
        "jaxhighway": results,
        "reset_compile_and_run_s": reset_s,
        "peers": peers,
        "envpool_side": side,
        "ratios": ratios,
        "total_wall_s": time.perf_counter() - t_start,
    }


def _write(report: dict[str, Any], out: str) -> tuple[Path, Path]:
    json_path, md_path = _out_paths(out)
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(report, indent=2) + "\n")
    md_path.write_text(tables(report, CASE_LABELS, RATIO_NUM_ENVS))
    return json_path, md_path


if __name__ == "__main__":
    main()
