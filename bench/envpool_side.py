"""EnvPool throughput of one task, measured in whatever interpreter runs this file.

`bench/env_throughput.py` runs it with the Python of a side virtualenv that holds
another EnvPool release than the project venv (EnvPool 1.2.7 needs Python >= 3.12; the
project runs on 3.11):

    python3.12 -m venv bench/.venv-envpool127
    bench/.venv-envpool127/bin/pip install envpool==1.2.7
    bench/.venv-envpool127/bin/python bench/envpool_side.py --task Merge-v0 \
        --num-envs 1024 --threads 2 --steps 50 --repeats 3

It prints one JSON object on the last line of stdout: ``env_steps_per_s`` (median over
repeats of ``num_envs * steps / wall``), ``num_steps`` (env-steps per repeat),
``wall_s`` (median wall of one repeat), ``walls_s``, ``repeats``, ``num_envs``,
``num_threads``, ``episodes_finished`` (terminated or truncated, summed over the
timed repeats), ``envpool_version``, ``python`` and the task's defaults
(``observation_shape``, ``num_actions``, ``max_episode_steps``). With ``--list`` it
prints the highway-family task ids and their defaults instead.

The timing is the same as `bench/peers.py::envpool_steps_per_sec` (keep the two in
step): a synchronous pool (``batch_size == num_envs``), all random actions drawn from
``numpy.random.default_rng(seed)`` before timing, construction and the first reset
left out, EnvPool's own auto-reset on a finished env's next step counted as an
env-step. This file imports only numpy and envpool, so it runs in any venv that has
them.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from typing import Any

import numpy as np


def _spec_defaults(envpool, task: str) -> dict[str, Any]:
    spec = envpool.make_spec(task)
    config = spec.config._asdict() if hasattr(spec.config, "_asdict") else dict(spec.config)
    action_space = spec.action_space
    return {
        "observation_shape": (
            list(spec.observation_space.shape)
            if spec.observation_space.shape is not None
            else str(spec.observation_space)  # a Dict space (Parking)
        ),
        "num_actions": int(action_space.n) if hasattr(action_space, "n") else None,
        "action_space": str(action_space),
        "max_episode_steps": config.get("max_episode_steps"),
        "simulation_frequency": config.get("simulation_frequency"),
        "policy_frequency": config.get("policy_frequency"),
        "duration": config.get("duration"),
    }


def measure(
    task: str, num_envs: int, num_threads: int, num_steps: int, seed: int, repeats: int
) -> dict[str, Any]:
    """Steps/s of EnvPool ``task`` with ``num_envs`` envs on ``num_threads`` threads."""
    import envpool

    env = envpool.make_gymnasium(
        task, num_envs=num_envs, batch_size=num_envs, num_threads=num_threads, seed=seed
    )
    rng = np.random.default_rng(seed)
    actions = rng.integers(
        0, env.action_space.n, size=(repeats, num_steps, num_envs), dtype=np.int32
    )
    env.reset()
    walls = []
    episodes = 0
    for repeat_actions in actions:
        start = time.perf_counter()
        for step_actions in repeat_actions:
            _, _, terminated, truncated, _ = env.step(step_actions)
            episodes += int(np.count_nonzero(terminated | truncated))
        walls.append(time.perf_counter() - start)
    env.close()
    env_steps = num_envs * num_steps
    return {
        "task": task,
        "env_steps_per_s": statistics.median(env_steps / w for w in walls),
        "num_steps": env_steps,
        "wall_s": statistics.median(walls),
        "walls_s": walls,
        "repeats": repeats,
        "num_envs": num_envs,
        "num_threads": num_threads,
        "episodes_finished": episodes,
        "envpool_version": envpool.__version__,
        "python": platform.python_version(),
        **_spec_defaults(envpool, task),
    }


def list_tasks() -> dict[str, Any]:
    """The task ids of EnvPool's highway port (``envpool.highway``), with their defaults.

    Lower-case aliases (``merge-v0`` for ``Merge-v0``) are left out.
    """
    import envpool
    from envpool.registration import registry

    tasks = [
        t
        for t, (import_path, *_) in registry.specs.items()
        if import_path == "envpool.highway" and t[0].isupper()
    ]
    return {
        "envpool_version": envpool.__version__,
        "python": platform.python_version(),
        "tasks": {t: _spec_defaults(envpool, t) for t in sorted(tasks)},
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", help="EnvPool task id, e.g. Merge-v0")
    parser.add_argument("--num-envs", type=int, default=1024)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--steps", type=int, default=50, help="batched step calls per repeat")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--list", action="store_true", help="list the highway-family tasks")
    args = parser.parse_args(argv)
    if args.list:
        print(json.dumps(list_tasks()))
        return
    if not args.task:
        parser.error("--task is required (or --list)")
    result = measure(args.task, args.num_envs, args.threads, args.steps, args.seed, args.repeats)
    sys.stdout.write(json.dumps(result) + "\n")


if __name__ == "__main__":
    main()
