"""Roll out one episode of a policy and write it as a GIF or MP4 (highway-env's look).

Policies: `random` (uniform actions), `idle` (always IDLE), or `checkpoint` (the greedy
policy of a run written by examples/train_ippo.py, or any algorithm `algos.evaluation`
loads). With `--run-dir`, the env is the run's; otherwise `--env-id` with highway-env's
default config (single agent), or `--controlled-vehicles`/`--vehicles-count`.

    python examples/render_episode.py --policy idle --output rollout.gif
    python examples/render_episode.py --policy checkpoint --run-dir runs/ippo_... --every-frame
    python examples/render_episode.py --policy random --output episode.mp4 --every-frame

The frame rate is highway-env's (2 x policy_frequency, or 2 x simulation_frequency with
`--every-frame`); about 10 s on a 2-core CPU, most of it compiling the rollout.
"""

import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Literal

import jax
import jax.numpy as jnp
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import jaxhighway  # noqa: E402
from algos.reporting import checkpoint_policy  # noqa: E402
from jaxhighway import video  # noqa: E402

IDLE_ACTION = 1  # DiscreteMetaAction IDLE


@dataclasses.dataclass(frozen=True)
class Args:
    """Render one episode of a policy to a GIF/MP4."""

    policy: Literal["random", "idle", "checkpoint"] = "idle"
    """Which policy drives the controlled vehicles."""
    run_dir: str | None = None
    """Run folder with config.json + checkpoint.msgpack (needed for --policy checkpoint;
    with random/idle it only selects the run's env)."""
    output: str | None = None
    """Output .gif or .mp4 (default: <run-dir>/rollout.gif, or rollout_<policy>.gif)."""
    seed: int = 0
    """Seed of the episode (reset and random actions)."""
    seed_index: int = 0
    """Which training seed's network to use (checkpoints hold num_seeds networks)."""
    env_id: Literal["highway-v0", "highway-fast-v0"] = "highway-v0"
    """Env without --run-dir."""
    controlled_vehicles: int | None = None
    """Without --run-dir: number of controlled vehicles (default: highway-env's 1)."""
    vehicles_count: int | None = None
    """Without --run-dir: number of traffic vehicles (default: highway-env's)."""
    every_frame: bool = False
    """Render every simulation frame (smooth video) instead of one frame per env step."""
    agent: int = 0
    """Controlled vehicle the camera follows."""
    fps: float | None = None
    """Frames per second (default: highway-env's)."""
    num_steps: int | None = None
    """Env steps at most (default: a full episode)."""
    width: int | None = None
    """Frame width [px] (default: the env's screen_width, 600)."""
    height: int | None = None
    """Frame height [px] (default: the env's screen_height, 150)."""
    scaling: float | None = None
    """[px/m] (default: the env's scaling, 5.5)."""


def baseline_policy(env: jaxhighway.HighwayEnv, name: str):
    """`random` (uniform over the action space) or `idle` policy of `env`."""
    if name == "random":
        return lambda key, obs: jax.random.randint(key, env.action_shape, 0, env.num_actions)
    if name == "idle":
        return lambda key, obs: jnp.full(env.action_shape, IDLE_ACTION, jnp.int32)
    raise ValueError(f"unknown policy {name!r}; allowed: random, idle")


def main():
    args = tyro.cli(Args)
    t0 = time.perf_counter()
    if args.policy == "checkpoint" or args.run_dir is not None:
        if args.run_dir is None:
            raise SystemExit("--policy checkpoint needs --run-dir")
        from algos import evaluation

        config, network_params = evaluation.load_checkpoint(args.run_dir)
        if not 0 <= args.seed_index < jax.tree.leaves(network_params)[0].shape[0]:
            raise SystemExit(f"--seed-index {args.seed_index} is out of range for this run")
        env, env_params, policy = checkpoint_policy(config, network_params, args.seed_index)
    else:
        cfg = {}
        if args.controlled_vehicles is not None and args.controlled_vehicles > 1:
            cfg = jaxhighway.multi_agent_config(args.controlled_vehicles, args.vehicles_count or 10)
        elif args.vehicles_count is not None:
            cfg = {"vehicles_count": args.vehicles_count}
        env, env_params = jaxhighway.make(args.env_id, cfg)
    if args.policy != "checkpoint":
        policy = baseline_policy(env, args.policy)
    default = Path(args.run_dir) / "rollout.gif" if args.run_dir else f"rollout_{args.policy}.gif"
    output = Path(args.output or default)
    render_kwargs = {
        k: v
        for k, v in (("width", args.width), ("height", args.height), ("scaling", args.scaling))
        if v is not None
    }
    info = video.rollout_gif(
        env, env_params, policy, jax.random.key(args.seed), output, agent=args.agent,
        every_frame=args.every_frame, fps=args.fps, num_steps=args.num_steps, **render_kwargs,
    )  # fmt: skip
    info["wall_s"] = round(time.perf_counter() - t0, 2)
    print(json.dumps(info))


if __name__ == "__main__":
    main()
