"""Bit-exact replay of highway-env's seeded reset on the host (NumPy, not jit).

`reset_from_highway_seed(env, params, seed)` builds the state that highway-env 1.12.1's
`env.reset(seed=seed)` builds, without importing highway-env: it replays the env's NumPy
draw sequence with NumPy's own generator and the same method calls, in the same order:

* gymnasium seeds `np.random.Generator(PCG64(SeedSequence(seed)))`; `PCG64(seed)` is that.
* `Vehicle.create_random`: the two `choice(list_of_one)` segment draws consume nothing
  (`integers(0, 1)` has range 0); the lane is `choice(n_lanes)` = `integers(0, n_lanes)`
  (NumPy's buffered 32-bit Lemire draw, which uses alternately the low and high halves of
  one 64-bit output; nothing for one lane; skipped for controlled vehicles when
  `initial_lane_id` is set); then the traffic speed `uniform(0.7, 0.8) * speed_limit`
  (none for controlled vehicles, speed 25.0); then the gap jitter `uniform(0.9, 1.1)`.
  `uniform` takes fresh 64-bit outputs and never touches the 32-bit buffer.
* `IDMVehicle.randomize_behavior`: `DELTA = uniform(3.5, 4.5)` after each traffic spawn;
  `LinearVehicle.randomize_behavior` (and its Aggressive/Defensive subclasses) first draws
  `uniform(size=3)` and `uniform(size=2)` for its acceleration and steering parameters.
* `HighwayEnv._create_vehicles`: controlled vehicle k, then its `near_split` bin of traffic
  (larger bins first), for k = 1..K.

All spawn values are computed in float64 with highway-env's operation order and only then
cast to the env's float dtype, so with `jax_enable_x64` on the state is bit-equal to
`parity.from_highway_env(hw_env)` after `hw_env.reset(seed=seed)` (and so is the
observation, which both compute from that state). In float32 every float field is the
float32 rounding of highway-env's value.

Source: highway_env/envs/highway_env.py::HighwayEnv._create_vehicles,
highway_env/vehicle/kinematics.py::Vehicle.create_random,
highway_env/vehicle/behavior.py::IDMVehicle.__init__/randomize_behavior,
highway_env/vehicle/controller.py::MDPVehicle.__init__/speed_to_index,
gymnasium/utils/seeding.py::np_random
"""

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxhighway.behaviors import IDM, class_id, host_behavior_row, stack_rows
from jaxhighway.config_params import target_speeds as config_target_speeds
from jaxhighway.constants import LANE_WIDTH
from jaxhighway.continuous_actions import as_kinematic_controlled
from jaxhighway.numerics import O0_COMPILER_OPTIONS
from jaxhighway.params import EnvParams, near_split
from jaxhighway.scenarios.highway import spawn_layout
from jaxhighway.straight_road_env import HighwayEnv
from jaxhighway.types import EnvState, Vehicles
from jaxhighway.utils import float_dtype

EGO_SPEED = 25.0  # [m/s] highway_env/envs/highway_env.py::_create_vehicles (speed=25.0)


def _scalar(name: str, value: Array) -> np.ndarray:
    a = np.asarray(value)
    if a.ndim != 0:
        raise ValueError(
            f"params.{name} has shape {a.shape}; reset_from_highway_seed takes unbatched "
            "params (call it once per seed and stack the states to batch)"
        )
    return a


def _host_float(name: str, value: Array, config_value: Any) -> float:
    """A float parameter at full (float64) precision.

    `params` holds floats in the env's dtype; in float32 `params.ego_spacing` = 1.2 is
    not highway-env's 1.2. Where the parameter is the rounding of the env's config value,
    the config value is used, so the replay stays exact in float32 too; a parameter the
    caller changed is used as given.
    """
    a = _scalar(name, value)
    exact = float(config_value)
    return exact if np.asarray(exact, a.dtype) == a else float(a)


def _spawn_arrays(env: HighwayEnv, params: EnvParams, seed: int) -> dict[str, np.ndarray]:
    """highway-env's reset spawn, in float64 NumPy, in `road.vehicles` order."""
    c = env.env_config
    cfg = env.config
    act = cfg["action"]
    act = act["action_config"] if act["type"] == "MultiAgentAction" else act

    ego_spacing = _host_float("ego_spacing", params.ego_spacing, cfg["ego_spacing"])
    density = _host_float("vehicles_density", params.vehicles_density, cfg["vehicles_density"])
    speed_limit = float(_scalar("speed_limit", params.speed_limit))
    lane_change_delay = float(_scalar("lane_change_delay", params.mobil.lane_change_delay))
    delta_range = np.asarray(params.idm.delta_range, np.float64)
    if delta_range.shape != (2,):
        raise ValueError(f"params.idm.delta_range has shape {delta_range.shape}, expected (2,)")
    delta_lo, delta_hi = float(delta_range[0]), float(delta_range[1])
    ts = np.asarray(params.target_speeds)
    if ts.shape != (c.num_target_speeds,):
        raise ValueError(
            f"params.target_speeds has shape {ts.shape}, expected ({c.num_target_speeds},)"
        )
    cfg_ts = np.asarray(config_target_speeds(act), np.float64)
    target_speeds = cfg_ts if np.array_equal(cfg_ts.astype(ts.dtype), ts) else ts.astype(np.float64)
    lane_id = int(_scalar("initial_lane_id", params.initial_lane_id))
    if not -1 <= lane_id < c.lanes_count:
        raise ValueError(
            f"params.initial_lane_id={lane_id} is not allowed; it must be -1 (random) or "
            f"in [0, {c.lanes_count - 1}]"
        )
    initial_lane_id = None if lane_id < 0 else lane_id

    rng = np.random.Generator(np.random.PCG64(seed))
    n_lanes = c.lanes_count
    lane_factor = np.exp(-5 / 40 * n_lanes)
    xs: list[np.float64] = []
    lanes, speeds, deltas = [], [], []

    def create_random(speed, lane, spacing):
        # `_from`, `_to`: choice() of a one-element list, no draw.
        if lane is None:
            lane = int(rng.integers(0, n_lanes))  # np_random.choice(n_lanes)
        if speed is None:
            speed = rng.uniform(0.7 * speed_limit, 0.8 * speed_limit)
        default_spacing = 12 + 1.0 * speed
        offset = spacing * default_spacing * lane_factor
        # Longitudinal coordinate on a straight lane at angle 0 is x itself.
        x0 = np.max(xs) if len(xs) else 3 * offset
        x0 += offset * rng.uniform(0.9, 1.1)
        xs.append(np.float64(x0))
        lanes.append(lane)
        speeds.append(np.float64(speed))

    kind = class_id(cfg["other_vehicles_type"])
    behaviors = []
    for others in near_split(c.vehicles_count, c.controlled_vehicles):
        create_random(EGO_SPEED, initial_lane_id, ego_spacing)
        deltas.append(0.0)
        if c.mixed_traffic:
            behaviors.append(host_behavior_row(IDM, None, params))
        for _ in range(others):
            create_random(None, None, 1 / density)
            if c.mixed_traffic:
                behaviors.append(host_behavior_row(kind, rng, params))
            deltas.append(rng.uniform(low=delta_lo, high=delta_hi))

    x = np.asarray(xs, np.float64)
    lane = np.asarray(lanes, np.int64)
    # lane.position(x0, 0) = start + x0 * (1, 0) + 0 * (-0, 1), start = (0, 4 id).
    position = np.stack([x, lane * LANE_WIDTH], axis=-1).astype(np.float64)
    is_controlled = spawn_layout(c)
    # IDMVehicle.__init__: timer = (np.sum(position) * np.pi) % LANE_CHANGE_DELAY.
    timer = np.array(
        [
            0.0 if ctl else (np.sum(p) * np.pi) % lane_change_delay
            for p, ctl in zip(position, is_controlled, strict=True)
        ],
        np.float64,
    )
    # MDPVehicle.__init__: speed_index = speed_to_index(25), target = index_to_speed.
    u = (EGO_SPEED - target_speeds[0]) / (target_speeds[-1] - target_speeds[0])
    speed_index = int(np.clip(np.round(u * (target_speeds.size - 1)), 0, target_speeds.size - 1))
    speed = np.asarray(speeds, np.float64)
    target_speed = np.where(is_controlled, target_speeds[speed_index], speed)
    return {
        "position": position,
        "speed": speed,
        "lane": lane,
        "target_speed": target_speed,
        "speed_index": np.where(is_controlled, speed_index, 0),
        "timer": timer,
        "delta": np.asarray(deltas, np.float64),
        "is_controlled": is_controlled,
        "behavior": stack_rows(behaviors) if c.mixed_traffic else None,
    }


def reset_from_highway_seed(
    env: HighwayEnv, params: EnvParams, seed: int
) -> tuple[Array, EnvState]:
    """The episode highway-env's `hw_env.reset(seed=seed)` starts, bit-exactly.

    A host-side replay of highway-env 1.12.1's NumPy PCG64 draw sequence (see the module
    docstring); highway-env itself is not needed. Every controlled and traffic vehicle gets
    highway-env's spawn lane, position, speed, MDP speed index and target speed, IDM timer
    and DELTA, in `road.vehicles` order. With `jax_enable_x64` on the state equals
    `parity.from_highway_env(hw_env)`'s bit for bit, and so the observation equals
    highway-env's; in float32 each float is the float32 rounding of highway-env's value.

    Not jittable (it runs NumPy on the host); use `env.reset(key, params)` for sampled
    resets inside jit/vmap. Call it once per seed and stack the states to batch.

    Args:
        env: from `jaxhighway.make` (its config must be the one highway-env runs).
        params: unbatched params; `ego_spacing`, `vehicles_density`, `initial_lane_id`,
            `target_speeds`, `speed_limit` and `idm.delta_range` are read from them.
        seed: the gymnasium seed, a Python (or NumPy) int >= 0.

    Returns:
        (obs, state): `env.observe(state)` and `EnvState(vehicles, time=0, steps=0)`.

    Raises:
        ValueError: `seed` is not an int >= 0, params are batched or out of range, or the
            env mixes traffic classes (`other_vehicles_mixture`, which highway-env has not).

    Example:
        >>> env, params = jaxhighway.make("highway-v0")
        >>> obs, state = jaxhighway.reset_from_highway_seed(env, params, 42)
        >>> # == highway-env's gym.make("highway-v0").reset(seed=42)
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be an int >= 0 (as gymnasium requires); got {seed!r}")
    if hasattr(env, "episode_start"):  # an observation wrapper: its own first observation
        _, state = reset_from_highway_seed(env.inner, params, seed)
        return env.episode_start(state, params)
    _check_replayable(env)
    if not isinstance(env, HighwayEnv):  # a road-network scenario replays its own draws
        draws = env.scenario.seed_draws(env, params, int(seed))
        vehicles = as_kinematic_controlled(_placed(env)(params, *draws), env.env_config)
        f = float_dtype()
        state = EnvState(vehicles=vehicles, time=jnp.zeros((), f), steps=jnp.zeros((), jnp.int32))
        return _observed(env)(state, params), state
    s = _spawn_arrays(env, params, int(seed))
    c = env.env_config
    f = float_dtype()
    n = c.num_vehicles
    lane = jnp.asarray(s["lane"], jnp.int32)
    is_controlled = jnp.asarray(s["is_controlled"])
    vehicles = Vehicles(
        position=jnp.asarray(s["position"], f),
        heading=jnp.zeros(n, f),
        speed=jnp.asarray(s["speed"], f),
        lane_index=lane,
        target_lane_index=lane,
        target_speed=jnp.asarray(s["target_speed"], f),
        speed_index=jnp.asarray(s["speed_index"], jnp.int32),
        timer=jnp.asarray(s["timer"], f),
        delta=jnp.asarray(s["delta"], f),
        crashed=jnp.zeros(n, bool),
        impact=jnp.zeros((n, 2), f),
        has_impact=jnp.zeros(n, bool),
        check_collisions=jnp.asarray(s["is_controlled"] | c.traffic_check_collisions),
        is_controlled=is_controlled,
        behavior=s["behavior"],
    )
    state = EnvState(
        vehicles=as_kinematic_controlled(vehicles, c),
        time=jnp.zeros((), f),
        steps=jnp.zeros((), jnp.int32),
    )
    return _observed(env)(state, params), state


def _check_replayable(env) -> None:
    """Raise ValueError where the env's traffic is jaxhighway's own, not one highway-env
    can draw: a class mixture, or `randomize_behavior` other than the scenario's."""
    if env.config.get("other_vehicles_mixture") is not None:
        raise ValueError(
            "reset_from_highway_seed replays highway-env's draws, and highway-env has no "
            "other_vehicles_mixture (one class per road): use env.reset(key, params)"
        )
    choice = env.config.get("randomize_behavior")
    if choice is None:
        return
    # highway-v0 randomises every traffic vehicle; a network scenario says which.
    own = np.asarray(True if isinstance(env, HighwayEnv) else env.scenario.randomized_traffic)
    if not np.all(own == choice):
        which = "every" if np.all(own) else "no" if not np.any(own) else "only some"
        raise ValueError(
            f"reset_from_highway_seed replays highway-env's draws, and highway-env's "
            f"{env.env_config.env_id} calls randomize_behavior on {which} traffic vehicle "
            f"(randomize_behavior={choice} is jaxhighway's)"
        )


# Compiled once at -O0 (`numerics.O0_COMPILER_OPTIONS`) rather than run op by op as eager
# ops (one compile per op: 14-22 s on a road network's first call; 1.4 s compiled). -O0
# keeps XLA from fusing multiply-adds in scalar code, not in its vector loops, so this is
# checked, not guaranteed, to round as the eager replay: the same bits on 8 seeds of 11
# ids and in `tests/test_seeding.py`; in bit-exact mode's FMA-free process nothing is
# fused. Cached per env (envs hash by config).
@functools.lru_cache(maxsize=64)
def _placed(env):
    return jax.jit(functools.partial(env.scenario.vehicles, env),
                   compiler_options=O0_COMPILER_OPTIONS)  # fmt: skip


@functools.lru_cache(maxsize=64)
def _observed(env):
    return jax.jit(env.observe, compiler_options=O0_COMPILER_OPTIONS)
