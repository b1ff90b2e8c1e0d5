"""highway-v0 and highway-fast-v0 (highway_env/envs/highway_env.py): the straight road,
simulated on its fast path (`HighwayEnv`: x-sorted neighbour index and collision broad
phase, closed-form lane geometry), and its random spawn with `jax.random`: a port of
HighwayEnv._create_vehicles, Vehicle.create_random and IDMVehicle.randomize_behavior
(highway-env 1.12.1), in distribution (the NumPy stream itself is replayed on the host by
`jaxhighway.seeding`)."""

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxhighway.action_config import VEHICLE_ACTION_TYPES
from jaxhighway.behaviors import draw_behaviors
from jaxhighway.config import highway_defaults, validate_highway
from jaxhighway.constants import LANE_WIDTH
from jaxhighway.controller import speed_to_index
from jaxhighway.params import EnvConfig, EnvParams
from jaxhighway.types import Vehicles
from jaxhighway.utils import float_dtype


def spawn_layout(config: EnvConfig) -> np.ndarray:
    """(num_vehicles,) bool, True at controlled slots (interleaved creation order)."""
    is_controlled = np.zeros(config.num_vehicles, bool)
    is_controlled[list(config.controlled_index)] = True
    return is_controlled


def build_vehicles(
    lane: Array,
    x: Array,
    speed: Array,
    delta: Array,
    params: EnvParams,
    config: EnvConfig,
) -> Vehicles:
    """Vehicles on lane centres at heading 0, as `create_random` and the constructors set them.

    Args:
        lane: (num_vehicles,) int spawn lanes.
        x: (num_vehicles,) spawn positions [m].
        speed: (num_vehicles,) spawn speeds [m/s] (25 for controlled vehicles).
        delta: (num_vehicles,) IDM exponents (ignored for controlled vehicles).
        params, config: env params and static config.

    Source: highway_env/vehicle/behavior.py::IDMVehicle.__init__,
    highway_env/vehicle/controller.py::MDPVehicle.__init__
    """
    f = float_dtype()
    is_controlled = jnp.asarray(spawn_layout(config))
    lane = lane.astype(jnp.int32)
    position = jnp.stack([x, LANE_WIDTH * lane.astype(f)], axis=-1).astype(f)
    speed = speed.astype(f)
    mdp_index = speed_to_index(speed, params.target_speeds)
    target_speed = jnp.where(is_controlled, params.target_speeds[mdp_index], speed)
    timer = jnp.mod((position[:, 0] + position[:, 1]) * jnp.pi, params.mobil.lane_change_delay)
    n = config.num_vehicles
    return Vehicles(
        position=position,
        heading=jnp.zeros(n, f),
        speed=speed,
        lane_index=lane,
        target_lane_index=lane,
        target_speed=target_speed.astype(f),
        speed_index=jnp.where(is_controlled, mdp_index, 0).astype(jnp.int32),
        timer=jnp.where(is_controlled, 0.0, timer).astype(f),
        delta=jnp.where(is_controlled, 0.0, delta).astype(f),
        crashed=jnp.zeros(n, bool),
        impact=jnp.zeros((n, 2), f),
        has_impact=jnp.zeros(n, bool),
        check_collisions=is_controlled | config.traffic_check_collisions,
        is_controlled=is_controlled,
    )


def spawn_vehicles(key: Array, params: EnvParams, config: EnvConfig) -> Vehicles:
    """Sample highway-env's spawn distribution.

    Lanes are uniform (or `initial_lane_id` for controlled vehicles), traffic speeds
    U(0.7, 0.8) x speed limit, each vehicle spawns ahead of all earlier ones by
    spacing (12 + v) exp(-5/40 lanes) U(0.9, 1.1) (the first at 3x that offset), with
    spacing `ego_spacing` for controlled vehicles and 1/density for traffic, and
    DELTA ~ U(delta_range).

    Args:
        key: PRNG key.
        params, config: env params and static config.

    Source: highway_env/vehicle/kinematics.py::Vehicle.create_random
    """
    f = float_dtype()
    n = config.num_vehicles
    is_controlled = jnp.asarray(spawn_layout(config))
    key_lane, key_speed, key_gap, key_delta = jax.random.split(key, 4)
    lane = jax.random.randint(key_lane, (n,), 0, config.lanes_count, jnp.int32)
    fixed = is_controlled & (params.initial_lane_id >= 0)
    lane = jnp.where(fixed, params.initial_lane_id, lane)
    limit = params.speed_limit
    speed = jnp.where(
        is_controlled,
        jnp.asarray(25.0, f),
        jax.random.uniform(key_speed, (n,), f, 0.7 * limit, 0.8 * limit),
    )
    spacing = jnp.where(is_controlled, params.ego_spacing, 1 / params.vehicles_density)
    offset = spacing * (12 + 1.0 * speed) * jnp.exp(-5 / 40 * config.lanes_count)
    jitter = jax.random.uniform(key_gap, (n,), f, 0.9, 1.1)
    gaps = offset * jitter
    x = 3 * offset[0] + jnp.cumsum(gaps)
    lo, hi = params.idm.delta_range[0], params.idm.delta_range[1]
    delta = jax.random.uniform(key_delta, (n,), f, lo, hi)
    vehicles = build_vehicles(lane, x, speed, delta, params, config)
    if config.mixed_traffic:  # HighwayEnv._create_vehicles calls randomize_behavior
        key_behavior = jax.random.fold_in(key, 1)
        behavior = draw_behaviors(key_behavior, ~is_controlled, params)
        vehicles = vehicles.replace(behavior=behavior)
    return vehicles


class HighwayScenario:
    observation_types = (
        "Kinematics", "TimeToCollision", "OccupancyGrid", "LidarObservation",
        "GrayscaleObservation",
    )  # fmt: skip
    action_types = VEHICLE_ACTION_TYPES
    name = "highway"
    ids = ("highway-v0", "highway-fast-v0")

    def default_config(self, env_id: str) -> dict:
        return highway_defaults(env_id)

    def validate(self, cfg: dict) -> None:
        validate_highway(cfg)

    def build(self, env_id: str, cfg: dict, checked: bool, bit_exact: bool):
        from jaxhighway.config_params import build
        from jaxhighway.straight_road_env import HighwayEnv

        env_config, params = build(env_id, cfg)
        return HighwayEnv(env_config, cfg, checked=checked, bit_exact=bit_exact), params


HIGHWAY = HighwayScenario()
