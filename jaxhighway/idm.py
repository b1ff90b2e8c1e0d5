"""Intelligent Driver Model. Port of highway_env/vehicle/behavior.py::IDMVehicle.acceleration
and IDMVehicle.desired_gap (highway-env 1.12.1)."""

import jax
import jax.numpy as jnp
from jax import Array

from jaxhighway.params import EnvParams, IDMParams
from jaxhighway.types import Vehicles
from jaxhighway.utils import not_zero


def desired_gap(
    speed: Array, velocity: Array, direction: Array, front_velocity: Array, idm: IDMParams
) -> Array:
    """Desired gap d* = d0 + v T + v dv / (2 sqrt(ab)) [m], with no max(0, .) clamp.

    Args:
        speed: (...,) ego speed [m/s]; velocity, direction: (..., 2) ego velocity [m/s]
            and unit heading; front_velocity: (..., 2) front vehicle velocity [m/s].
        idm: IDM constants.

    Source: highway_env/vehicle/behavior.py::IDMVehicle.desired_gap
    """
    ab = -idm.comfort_acc_max * idm.comfort_acc_min
    rel = velocity - front_velocity
    dv = rel[..., 0] * direction[..., 0] + rel[..., 1] * direction[..., 1]
    return (
        idm.distance_wanted + speed * idm.time_wanted + speed * dv / (2 * jnp.sqrt(ab))
    )


def idm_acceleration(
    delta: Array,
    ego_speed: Array,
    ego_target_speed: Array,
    ego_x: Array,
    ego_velocity: Array,
    ego_direction: Array,
    has_front: Array,
    front_x: Array,
    front_velocity: Array,
    params: EnvParams,
) -> Array:
    """IDM acceleration [m/s2] of an ego behind an optional front vehicle (unclipped).

    The exponent `delta` and the constants are those of the deciding IDM vehicle, which
    may differ from the ego (as in MOBIL). All arrays share one shape (...,), with a
    trailing 2 for velocity and direction.

    Source: highway_env/vehicle/behavior.py::IDMVehicle.acceleration
    """
    idm = params.idm
    target = jnp.clip(ego_target_speed, 0, params.speed_limit)
    acc = idm.comfort_acc_max * (
        1 - jnp.power(jnp.maximum(ego_speed, 0) / jnp.abs(not_zero(target)), delta)
    )
    d = front_x - ego_x
    gap = desired_gap(ego_speed, ego_velocity, ego_direction, front_velocity, idm)
    interaction = idm.comfort_acc_max * jnp.power(gap / not_zero(d), 2)
    return jnp.where(has_front, acc - interaction, acc)


@jax.named_scope("idm.pair_acceleration")
def pair_acceleration(
    vehicles: Vehicles, decider: Array, ego: Array, front: Array, params: EnvParams
) -> Array:
    """IDM acceleration that vehicle `decider` predicts for `ego` behind `front`.

    Args:
        vehicles: the state.
        decider: (...,) int slots of the deciding IDM vehicles (their delta is used).
        ego: (...,) int slots of the egos, -1 for none (acceleration 0).
        front: (...,) int slots of the front vehicles, -1 for none (free road).
        params: env params.

    Returns:
        (...,) [m/s2].
    """
    direction = vehicles.direction
    velocity = vehicles.speed[:, None] * direction
    e = jnp.maximum(ego, 0)
    f = jnp.maximum(front, 0)
    acc = idm_acceleration(
        vehicles.delta[decider],
        vehicles.speed[e],
        vehicles.target_speed[e],
        vehicles.position[e, 0],
        velocity[e],
        direction[e],
        front >= 0,
        vehicles.position[f, 0],
        velocity[f],
        params,
    )
    return jnp.where(ego >= 0, acc, 0.0)
