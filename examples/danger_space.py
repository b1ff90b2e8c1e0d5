"""A hand-made "danger space" observation, and tabular Q-learning on it.

One of the highway studies this project serves discretises the road around the ego into
a small table of danger levels and trains tabular Q-learning with DiscreteMetaAction on
it. This file is that observation written as a pure function of the env state, plugged
in with `jaxhighway.with_observation`: the way to give any jaxhighway env an observation
of your own.

The state index, one per controlled vehicle (3^3 * 3 = 81 states):
- for the lane to the left, the ego's lane and the lane to the right, a danger level:
  2 if the lane does not exist, if another vehicle is alongside (bumpers within 10 m; on
  a side lane only), if the nearest vehicle ahead is closer than 10 m bumper to bumper,
  or would be reached in under 2 s at the current closing speed; 1 if it is closer than
  30 m or reached in under 6 s; 0 otherwise;
- the ego's speed bin: below 22 m/s, 22-27 m/s, above 27 m/s (highway-v0 rewards speeds
  in [20, 30] m/s).

    python examples/danger_space.py                 # trains for ~1-2 min, then evaluates
"""

import argparse
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import jaxhighway  # noqa: E402
from algos import tabular_q  # noqa: E402
from jaxhighway import metrics  # noqa: E402
from jaxhighway.constants import LENGTH  # noqa: E402

LEVELS = 3  # danger levels per lane
SPEED_EDGES = (22.0, 27.0)  # [m/s]
NUM_STATES = LEVELS**3 * (len(SPEED_EDGES) + 1)

ALONGSIDE = 10.0  # [m] bumper gap under which a side vehicle blocks a lane change
NEAR, CLOSE = 30.0, 10.0  # [m] bumper gaps of levels 1 and 2
SLOW_TTC, FAST_TTC = 6.0, 2.0  # [s] time to reach the vehicle ahead, levels 1 and 2


def lane_danger(gap: jax.Array, closing: jax.Array, alongside: jax.Array) -> jax.Array:
    """Danger level of one lane from its nearest vehicle ahead.

    Args:
        gap: () bumper-to-bumper distance to the nearest vehicle ahead [m] (inf: none).
        closing: () ego speed minus its speed [m/s].
        alongside: () bool, a vehicle within `ALONGSIDE` m of the ego (blocks the lane).

    Returns:
        () int32 in {0, 1, 2}.
    """
    ttc = jnp.where(closing > 0, gap / jnp.maximum(closing, 1e-6), jnp.inf)
    danger = (gap < CLOSE) | (ttc < FAST_TTC) | alongside
    caution = (gap < NEAR) | (ttc < SLOW_TTC)
    return jnp.where(danger, 2, jnp.where(caution, 1, 0)).astype(jnp.int32)


def danger_index(vehicles: jaxhighway.Vehicles, ego: jax.Array, lanes_count: int) -> jax.Array:
    """The danger-space state index of vehicle `ego` on the straight highway.

    Args:
        vehicles: the env state's vehicles (N of them).
        ego: () int32 slot of the observing vehicle.
        lanes_count: the road's lanes.

    Returns:
        () int32 in [0, NUM_STATES).
    """
    x, lane, speed = vehicles.position[:, 0], vehicles.lane_index, vehicles.speed
    others = jnp.arange(x.shape[0]) != ego
    if vehicles.present is not None:
        others = others & vehicles.present
    dx = x - x[ego]
    bumper = jnp.abs(dx) - LENGTH  # bumper-to-bumper distance [m]
    ego_lane = lane[ego]

    def level(offset):
        target = ego_lane + offset
        in_lane = others & (lane == target)
        ahead = in_lane & (dx > 0)
        nearest = jnp.argmin(jnp.where(ahead, dx, jnp.inf))
        gap = jnp.where(jnp.any(ahead), bumper[nearest], jnp.inf)
        alongside = (offset != 0) & jnp.any(in_lane & (bumper < ALONGSIDE))
        exists = (target >= 0) & (target < lanes_count)
        return jnp.where(exists, lane_danger(gap, speed[ego] - speed[nearest], alongside), 2)

    left, same, right = level(-1), level(0), level(1)
    speed_bin = jnp.searchsorted(jnp.asarray(SPEED_EDGES, speed.dtype), speed[ego]).astype(
        jnp.int32
    )
    return ((left * LEVELS + same) * LEVELS + right) * (len(SPEED_EDGES) + 1) + speed_bin


def danger_observation(env: jaxhighway.Env):
    """`observe_fn(state, params)` for `jaxhighway.with_observation`: the danger index of
    every controlled vehicle, (num_agents,) int32, or () in single-agent mode."""
    observers = jnp.asarray(env.controlled if env.multi_agent else env.controlled[:1])
    lanes_count = env.env_config.lanes_count

    def observe(state, params):
        obs = jax.vmap(danger_index, in_axes=(None, 0, None))(state.vehicles, observers,
                                                              lanes_count)  # fmt: skip
        return obs if env.multi_agent else obs[0]

    return observe


def make_danger_env(env_id: str = "highway-v0", config: dict | None = None):
    """`jaxhighway.make(env_id, config)` with the danger index as its observation."""
    env, params = jaxhighway.make(env_id, config)
    return jaxhighway.with_observation(env, params, danger_observation(env)), params


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env-id", default="highway-v0")
    parser.add_argument("--total-timesteps", type=int, default=200_000)
    parser.add_argument("--num-envs", type=int, default=256)
    parser.add_argument("--eval-episodes", type=int, default=256)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    env, params = make_danger_env(args.env_id)
    config = tabular_q.Config(num_envs=args.num_envs, total_timesteps=args.total_timesteps,
                              seed=args.seed)  # fmt: skip
    fns = tabular_q.make_train_fns(config, env, params, NUM_STATES)
    chunk = max(fns.num_iterations // 10, 1)
    run_chunk = jax.jit(lambda rs: jax.lax.scan(fns.iteration, rs, None, chunk))
    rs = jax.jit(fns.init)(jax.random.key(args.seed))
    t0 = time.perf_counter()
    for c in range(fns.num_iterations // chunk):
        rs, stats = jax.block_until_ready(run_chunk(rs))
        episodes = max(int(stats["episodes"].sum()), 1)
        print(f"[{c + 1:>2}/{fns.num_iterations // chunk}] env steps {int(rs.env_steps):>9,d}"
              f" | return {float(stats['return_sum'].sum()) / episodes:6.2f}"
              f" | crash {float(stats['crash_sum'].sum()) / episodes:6.1%}"
              f" | epsilon {float(stats['epsilon'][-1]):.2f}"
              f" | cells visited {int(stats['visited_cells'][-1])}"
              f" | {time.perf_counter() - t0:6.1f} s")  # fmt: skip
    q = rs.q
    record, ret = jax.jit(
        lambda key: metrics.rollout(
            env, params, lambda k, obs: tabular_q.greedy_action(q, obs), key, args.eval_episodes
        )
    )(jax.random.key(10_000))
    ret = np.asarray(ret)[:, 0]
    crashed = np.asarray(jnp.any(record.crashed & record.valid, axis=0))[:, 0]
    print(f"greedy policy on {args.eval_episodes} episodes: return {ret.mean():.2f} +- "
          f"{ret.std():.2f}, crash rate {crashed.mean():.1%}")  # fmt: skip


if __name__ == "__main__":
    main()
