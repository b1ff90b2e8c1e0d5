"""Intelligent Driver Model. Port of highway_env/vehicle/behavior.py::IDMVehicle.acceleration
and IDMVehicle.desired_gap (highway-env 1.12.1)."""

import jax.numpy as jnp
from jax import Array

from jaxhighway.numerics import dot2, power
from jaxhighway.params import EnvParams, IDMParams
from jaxhighway.types import Vehicles
from jaxhighway.utils import divide, not_zero


def desired_gap(
    speed: Array,
    velocity: Array,
    direction: Array,
    front_velocity: Array,
    idm: IDMParams,
    exact: bool = False,
    time_wanted: Array | None = None,
) -> Array:
    """Desired gap d* = d0 + v T + v dv / (2 sqrt(ab)) [m], with no max(0, .) clamp.

    Args:
        speed: (...,) ego speed [m/s]; velocity, direction: (..., 2) ego velocity [m/s]
            and unit heading; front_velocity: (..., 2) front vehicle velocity [m/s].
        idm: IDM constants.
        exact: NumPy's rounding of the `np.dot` (see `jaxhighway.numerics`).
        time_wanted: the deciding vehicles' time gaps T [s] (broadcast), default
            `idm.time_wanted`.

    Source: highway_env/vehicle/behavior.py::IDMVehicle.desired_gap
    """
    ab = -idm.comfort_acc_max * idm.comfort_acc_min
    rel = velocity - front_velocity
    dv = dot2(rel[..., 0], rel[..., 1], direction[..., 0], direction[..., 1], exact)
    tau = idm.time_wanted if time_wanted is None else time_wanted
    return idm.distance_wanted + speed * tau + divide(speed * dv, 2 * jnp.sqrt(ab))


# Columns of the per-vehicle table that IDM reads about egos and front vehicles (and,
# where linear traffic models run, the raw target speed).
X, SPEED, RATIO, VX, VY, COS, SIN, TARGET = range(8)


def idm_table(
    vehicles: Vehicles,
    params: EnvParams,
    direction: Array | None = None,
    with_target: bool = False,
) -> Array:
    """(num_vehicles, 7) rows [x, speed, speed ratio, vx, vy, cos h, sin h] for IDM, and
    an 8th column, `with_target`: the unclipped target speed that a linear model reads
    (`getattr(ego, "target_speed", ego.speed)`: a kinematic controlled Vehicle, which has
    no target lane either, reads its speed).

    The speed ratio max(v, 0) / |not_zero(v0)| uses each vehicle's target speed clipped
    to the speed limit. Gathering whole rows once per neighbour set is much cheaper on
    XLA:CPU than gathering each field per query. `direction`: (num_vehicles, 2) (cos h,
    sin h) if already computed (XLA:CPU's sin and cos are slow).
    """
    v = vehicles
    target = jnp.clip(v.target_speed, 0, params.speed_limit)
    ratio = jnp.maximum(v.speed, 0) / jnp.abs(not_zero(target))
    direction = v.direction if direction is None else direction
    c, s = direction[:, 0], direction[:, 1]
    columns = [v.position[:, 0], v.speed, ratio, v.speed * c, v.speed * s, c, s]
    if with_target:
        kinematic = v.is_controlled & (v.target_lane_index < 0)
        columns.append(jnp.where(kinematic, v.speed, v.target_speed))
    return jnp.stack(columns, -1)


def free_road_term(ratio: Array, delta: Array, params: EnvParams, exact: bool = False) -> Array:
    """a (1 - ratio^delta) [m/s2], the IDM acceleration without a front vehicle."""
    return params.idm.comfort_acc_max * (1 - power(ratio, delta, exact))


def interaction_term(
    ego: Array,
    front: Array,
    params: EnvParams,
    exact: bool = False,
    time_wanted: Array | None = None,
) -> Array:
    """a (d* / not_zero(d))^2 [m/s2] of ego rows behind front rows (..., 7)."""
    idm = params.idm
    gap = desired_gap(
        ego[..., SPEED],
        ego[..., VX : VY + 1],
        ego[..., COS : SIN + 1],
        front[..., VX : VY + 1],
        idm,
        exact,
        time_wanted,
    )
    d = front[..., X] - ego[..., X]
    return idm.comfort_acc_max * jnp.power(gap / not_zero(d), 2)


def rows(table: Array, slots: Array) -> Array:
    """Rows of `table` at `slots` (-1 gives row 0; mask it with `slots >= 0`)."""
    return table[jnp.maximum(slots, 0)]


def acceleration(
    free: Array,
    ego: Array,
    front: Array,
    has_ego: Array,
    has_front: Array,
    params: EnvParams,
    exact: bool = False,
    time_wanted: Array | None = None,
) -> Array:
    """IDM acceleration from a precomputed free-road term and ego/front rows (...,)
    (`time_wanted`: the deciding vehicles' T, default `params.idm.time_wanted`).

    Source: highway_env/vehicle/behavior.py::IDMVehicle.acceleration
    """
    acc = jnp.where(
        has_front, free - interaction_term(ego, front, params, exact, time_wanted), free
    )
    return jnp.where(has_ego, acc, 0.0)
