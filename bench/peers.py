"""Throughput of the peer simulators that jaxhighway is benchmarked against.

Two peers are measured:

* **highway-env** (the reference Python implementation, ``highway-env==1.12.1``),
  stepped one ``env.step`` call at a time with seeded random actions.
* **EnvPool** (``pip install envpool``), whose C++ port of highway-env is
  stepped through its synchronous gymnasium-style API with
  ``batch_size == num_envs``.

Both functions return a plain dict so that ``bench/env_throughput.py`` can put
them side by side with jaxhighway. Running this file directly prints a table::

    python bench/peers.py
    python bench/peers.py --highway-steps 20 --envpool-num-envs 256
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import gymnasium as gym
import numpy as np

from jaxhighway import multi_agent_config

# The multi-agent highway-env setup used throughout the jaxhighway benchmarks.
MULTI_AGENT_CONFIG: dict[str, Any] = multi_agent_config(3, 10)

ENVPOOL_INSTALL_HINT = (
    "envpool is not installed; install it with "
    "`pip install envpool` (envpool 1.2.5 installs cleanly next to "
    "jax, numpy 2.x, gymnasium 1.x and highway-env 1.12.1)."
)


def _summarise(walls: list[float], steps_per_repeat: int) -> dict[str, Any]:
    """Turns per-repeat wall times into the result dict shared by both peers.

    Args:
        walls: Wall-clock seconds of each timed repeat.
        steps_per_repeat: Env-steps taken in each repeat.

    Returns:
        ``env_steps_per_s`` (median over repeats), ``num_steps`` (per repeat),
        ``wall_s`` (median wall time of one repeat) and ``repeats``.
    """
    return {
        "env_steps_per_s": statistics.median(steps_per_repeat / w for w in walls),
        "num_steps": steps_per_repeat,
        "wall_s": statistics.median(walls),
        "repeats": len(walls),
    }


def highway_env_steps_per_sec(
    env_id: str,
    config: dict[str, Any] | None,
    num_steps: int,
    seed: int = 0,
    repeats: int = 3,
) -> dict[str, Any]:
    """Measures the step throughput of the reference highway-env.

    One env-step is one ``env.step`` call, whatever the number of controlled
    vehicles. Actions are sampled from the (seeded) action space; for
    ``MultiAgentAction`` that space is a ``gymnasium.spaces.Tuple``, whose
    samples are the Python tuples highway-env requires. The environment is
    reset whenever an episode terminates or is truncated, and those resets
    are part of the timing; construction and the initial reset are not.

    Args:
        env_id: A highway-env id, e.g. ``"highway-v0"`` or ``"highway-fast-v0"``.
        config: highway-env config overrides, or ``None`` for the defaults.
        num_steps: ``env.step`` calls per timed repeat.
        seed: Seed for the initial reset and the action space.
        repeats: Number of timed repeats; the median rate is reported.

    Returns:
        A dict with ``env_steps_per_s``, ``num_steps``, ``wall_s`` and
        ``repeats`` (see ``_summarise``).
    """
    import highway_env  # noqa: F401  (registers the highway-env ids)

    kwargs = {} if config is None else {"config": config}
    env = gym.make(env_id, **kwargs)
    env.action_space.seed(seed)
    env.reset(seed=seed)
    walls = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(num_steps):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                env.reset()
        walls.append(time.perf_counter() - start)
    env.close()
    return _summarise(walls, num_steps)


def envpool_available() -> bool:
    """Returns whether ``envpool`` can be imported in this interpreter."""
    try:
        import envpool  # noqa: F401
    except ImportError:
        return False
    return True


def envpool_steps_per_sec(
    task_id: str,
    num_envs: int,
    num_threads: int,
    num_steps: int,
    seed: int = 0,
    repeats: int = 3,
) -> dict[str, Any]:
    """Measures the step throughput of EnvPool's C++ highway port.

    The pool is synchronous (``batch_size == num_envs``), so every ``step``
    call advances all ``num_envs`` environments. EnvPool resets finished
    environments itself on their next step; those reset steps are counted
    like any other. Random discrete actions are drawn before timing starts;
    construction and the initial reset are excluded from the timing.

    Args:
        task_id: An EnvPool task id, ``"Highway-v0"`` or ``"HighwayFast-v0"``
            (see ``envpool.list_all_envs()``).
        num_envs: Number of environments, which is also the batch size.
        num_threads: Worker threads of the pool.
        num_steps: Batched ``step`` calls per timed repeat.
        seed: Seed of the pool and of the action generator.
        repeats: Number of timed repeats; the median rate is reported.

    Returns:
        A dict with ``env_steps_per_s`` (``num_envs * num_steps / wall``),
        ``num_steps`` (env-steps per repeat, i.e. ``num_envs * num_steps``),
        ``wall_s``, ``repeats``, plus ``num_envs``, ``num_threads`` and the
        ``envpool_version``.

    Raises:
        ImportError: If envpool is not installed.
    """
    try:
        import envpool
    except ImportError as err:
        raise ImportError(ENVPOOL_INSTALL_HINT) from err

    env = envpool.make_gymnasium(
        task_id,
        num_envs=num_envs,
        batch_size=num_envs,
        num_threads=num_threads,
        seed=seed,
    )
    rng = np.random.default_rng(seed)
    actions = rng.integers(
        0, env.action_space.n, size=(repeats, num_steps, num_envs), dtype=np.int32
    )
    env.reset()
    walls = []
    for repeat_actions in actions:
        start = time.perf_counter()
        for step_actions in repeat_actions:
            env.step(step_actions)
        walls.append(time.perf_counter() - start)
    env.close()
    result = _summarise(walls, num_envs * num_steps)
    result.update(
        num_envs=num_envs,
        num_threads=num_threads,
        envpool_version=envpool.__version__,
    )
    return result


def main() -> None:
    """Runs the default peer measurements and prints them as a table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--highway-steps",
        type=int,
        default=30,
        help="env.step calls per repeat for highway-v0 and the multi-agent setup",
    )
    parser.add_argument(
        "--highway-fast-steps",
        type=int,
        default=150,
        help="env.step calls per repeat for highway-fast-v0",
    )
    parser.add_argument("--envpool-num-envs", type=int, default=1024)
    parser.add_argument("--envpool-threads", type=int, default=2)
    parser.add_argument(
        "--envpool-steps",
        type=int,
        default=50,
        help="batched step calls per repeat for EnvPool (> one 40-step episode)",
    )
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    rows: list[tuple[str, str, dict[str, Any] | None]] = []
    highway_cases = [
        ("highway-v0", "default", None, args.highway_steps),
        ("highway-fast-v0", "default", None, args.highway_fast_steps),
        (
            "highway-v0",
            "multi-agent (3 controlled, 10 vehicles)",
            MULTI_AGENT_CONFIG,
            args.highway_steps,
        ),
    ]
    for env_id, setup, config, steps in highway_cases:
        result = highway_env_steps_per_sec(env_id, config, steps, args.seed, args.repeats)
        rows.append((f"highway-env {env_id}", setup, result))

    envpool_setup = f"{args.envpool_num_envs} envs, {args.envpool_threads} threads"
    for task_id in ("Highway-v0", "HighwayFast-v0"):
        if envpool_available():
            result = envpool_steps_per_sec(
                task_id,
                args.envpool_num_envs,
                args.envpool_threads,
                args.envpool_steps,
                args.seed,
                args.repeats,
            )
        else:
            result = None
        rows.append((f"envpool {task_id}", envpool_setup, result))

    header = f"{'simulator':<28} {'setup':<42} {'env-steps/s':>12} {'steps':>8} {'wall s':>8}"
    print(header)
    print("-" * len(header))
    for name, setup, result in rows:
        if result is None:
            print(f"{name:<28} {setup:<42} {'not installed':>12}")
            continue
        print(
            f"{name:<28} {setup:<42} {result['env_steps_per_s']:>12.1f} "
            f"{result['num_steps']:>8d} {result['wall_s']:>8.2f}"
        )
    print(f"(median of {args.repeats} repeats; steps and wall s are per repeat)")


if __name__ == "__main__":
    main()
