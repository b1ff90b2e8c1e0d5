"""Reward per controlled vehicle. Port of highway_env/envs/highway_env.py::HighwayEnv._rewards
and _reward (highway-env 1.12.1), evaluated for every controlled vehicle: agent 0's value is
highway-env's scalar reward; agent k's is the same formula about controlled vehicle k (as
IntersectionEnv._agent_rewards does for intersections)."""

import jax.numpy as jnp
from jax import Array

from jaxhighway.params import EnvParams
from jaxhighway.road import is_on_road
from jaxhighway.types import Vehicles
from jaxhighway.utils import divide, lmap


def reward_components(
    vehicles: Vehicles, controlled: Array, params: EnvParams, lanes_count: int
) -> dict[str, Array]:
    """highway-env's reward terms for each controlled vehicle, (num_agents,) each.

    `right_lane_reward` uses the *target* lane of an MDP ego (a ControlledVehicle) and the
    current lane of a kinematic one (no target lane: -1), and `high_speed_reward` the
    forward speed v cos(h).

    Source: highway_env/envs/highway_env.py::HighwayEnv._rewards
    """
    v = vehicles
    target = v.target_lane_index[controlled]
    lane = jnp.where(target >= 0, target, v.lane_index[controlled])
    forward_speed = v.speed[controlled] * jnp.cos(v.heading[controlled])
    lo, hi = params.reward_speed_range[0], params.reward_speed_range[1]
    scaled_speed = lmap(forward_speed, (lo, hi), (0, 1))
    dtype = v.speed.dtype
    return {
        "collision_reward": v.crashed[controlled].astype(dtype),
        "right_lane_reward": divide(lane.astype(dtype), max(lanes_count - 1, 1)),
        "high_speed_reward": jnp.clip(scaled_speed, 0, 1),
        "on_road_reward": is_on_road(v.position[controlled], v.lane_index[controlled]).astype(
            dtype
        ),
    }


def combine_rewards(components: dict[str, Array], params: EnvParams) -> Array:
    """Weighted sum, optional normalisation to [0, 1], times the on-road indicator.

    Source: highway_env/envs/highway_env.py::HighwayEnv._reward
    """
    reward = (
        params.collision_reward * components["collision_reward"]
        + params.right_lane_reward * components["right_lane_reward"]
        + params.high_speed_reward * components["high_speed_reward"]
    )
    normalized = lmap(
        reward,
        (params.collision_reward, params.high_speed_reward + params.right_lane_reward),
        (0, 1),
    )
    reward = jnp.where(params.normalize_reward, normalized, reward)
    return reward * components["on_road_reward"]


def weighted_sum(weights: dict[str, Array], components: dict[str, Array], names) -> Array:
    """sum(config[name] * term for name, term in _rewards(...).items()), as highway-env's
    `_reward` adds it: Python's sum from 0, in the order of `names` (its `_rewards`)."""
    total = 0
    for name in names:
        total = total + weights[name] * components[name]
    return total
