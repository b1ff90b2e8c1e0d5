"""LinearVehicle's controllers, and the choice between them and the IDM per deciding
vehicle. Port of highway_env/vehicle/behavior.py::LinearVehicle.acceleration and
steering_control (highway-env 1.12.1); the models' parameters are in
`jaxhighway.behaviors`."""

import jax.numpy as jnp
from jax import Array

from jaxhighway import idm
from jaxhighway.behaviors import Behavior
from jaxhighway.constants import LENGTH, MAX_STEERING_ANGLE
from jaxhighway.numerics import dot2, dot3, elementwise, scalar_square
from jaxhighway.utils import not_zero, wrap_to_pi


def linear_acceleration(
    theta: Array,
    speed: Array,
    target: Array,
    front_speed: Array,
    d: Array,
    has_ego: Array,
    has_front: Array,
    time_wanted: Array,
    distance_wanted: Array,
    exact: bool = False,
) -> Array:
    """theta . [vt, dv, dp] [m/s2] of ego vehicles behind front vehicles.

    vt = target - speed; with a front vehicle dv = min(v_front - v, 0) and
    dp = min(d - (d0 + max(v, 0) T), 0), else 0; 0 without an ego vehicle.

    Args:
        theta: (num_vehicles, 3) the deciding vehicles' parameters.
        speed, target: (..., num_vehicles) the egos' speed and target speed [m/s]
            (`getattr(ego, "target_speed", ego.speed)`: their speed where they have none).
        front_speed: (..., num_vehicles) [m/s]; d: (..., num_vehicles) the egos'
            `lane_distance_to` the fronts [m].
        has_ego, has_front: (..., num_vehicles) bool.
        time_wanted: (num_vehicles,) the deciders' T [s]; distance_wanted: () d0 [m].
        exact: NumPy's rounding of the 3-vector `np.dot`.

    Source: highway_env/vehicle/behavior.py::LinearVehicle.acceleration_features
    """
    vt = target - speed
    d_safe = distance_wanted + jnp.maximum(speed, 0) * time_wanted
    dv = jnp.where(has_front, jnp.minimum(front_speed - speed, 0), 0.0)
    dp = jnp.where(has_front, jnp.minimum(d - d_safe, 0), 0.0)
    acc = dot3(theta[:, 0], theta[:, 1], theta[:, 2], vt, dv, dp, exact)
    return jnp.where(has_ego, acc, 0.0)


def decider_acceleration(
    deciders: Behavior | None,
    free: Array,
    ego: Array,
    front: Array,
    has_ego: Array,
    has_front: Array,
    params,
    exact: bool = False,
) -> Array:
    """The acceleration the deciding vehicles' own models predict for ego rows behind
    front rows: the IDM (`idm.acceleration`, free-road term `free`) or, for linear
    deciders, `linear_acceleration`. `deciders`: the deciding vehicles' behaviour rows
    (num_vehicles, ...), broadcast over the leading (candidate lane) axes of the rows;
    None: every decider is an IDM vehicle with `params.idm`'s time gap."""
    if deciders is None:
        return idm.acceleration(free, ego, front, has_ego, has_front, params, exact)
    tau = deciders.time_wanted
    by_idm = idm.acceleration(free, ego, front, has_ego, has_front, params, exact, tau)
    by_linear = linear_acceleration(
        deciders.acceleration, ego[..., idm.SPEED], ego[..., idm.TARGET], front[..., idm.SPEED],
        front[..., idm.X] - ego[..., idm.X], has_ego, has_front, tau,
        params.idm.distance_wanted, exact,
    )  # fmt: skip
    return jnp.where(deciders.linear, by_linear, by_idm)


def linear_steering_tangent(
    theta: Array,
    lateral: Array,
    lane_future_heading: Array | float,
    heading: Array,
    speed: Array,
    exact: bool = False,
) -> Array:
    """tan of LinearVehicle's steering angle theta . [wrap(h_lane - h) L / v, -r L / v^2]
    (v = not_zero(speed)), clipped to +-pi/3 as IDMVehicle.act clips it (...,).

    Args:
        theta: (..., 2) steering parameters; lateral: (...,) r on the target lane [m];
        lane_future_heading: the target lane's heading at s + speed TAU_PURSUIT [rad];
        heading, speed: (...,) [rad], [m/s].
        exact: NumPy's rounding (the 2-vector `np.dot`, `np.tan`).

    Source: highway_env/vehicle/behavior.py::LinearVehicle.steering_features
    """
    v = not_zero(speed)
    heading_feature = wrap_to_pi(lane_future_heading - heading, exact) * LENGTH / v
    lateral_feature = -lateral * LENGTH / scalar_square(v, exact)
    angle = dot2(theta[..., 0], theta[..., 1], heading_feature, lateral_feature, exact)
    angle = jnp.clip(angle, -MAX_STEERING_ANGLE, MAX_STEERING_ANGLE)
    return elementwise(lambda xp, a: xp.tan(a), angle, exact=exact)
