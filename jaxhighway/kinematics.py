"""Kinematic bicycle model. Port of highway_env/vehicle/kinematics.py::Vehicle.step and
Vehicle.clip_actions (highway-env 1.12.1)."""

from collections.abc import Callable

import jax
import jax.numpy as jnp
from jax import Array

from jaxhighway import trig
from jaxhighway.constants import LENGTH, MAX_SPEED, MIN_SPEED
from jaxhighway.numerics import elementwise
from jaxhighway.road import closest_lane_index
from jaxhighway.types import Vehicles
from jaxhighway.utils import divide


def heading_direction(heading: Array, exact: bool = False) -> Array:
    """(..., 2) unit vectors (cos, sin) of headings (...,) [rad].

    `exact`: XLA's cos and sin (bitwise NumPy's in float64); otherwise the polynomial
    ones of `jaxhighway.trig` (within an ulp, ~10x cheaper on XLA:CPU).
    """
    if exact:
        return jnp.stack([jnp.cos(heading), jnp.sin(heading)], axis=-1)
    return jnp.stack(trig.cos_sin(heading), axis=-1)


def clip_actions(
    speed: Array,
    crashed: Array,
    steering: Array,
    acceleration: Array,
    min_speed: Array | float = MIN_SPEED,
    max_speed: Array | float = MAX_SPEED,
) -> tuple[Array, Array]:
    """Crashed vehicles brake (a = -v) at zero steering; a is limited near the speed limits.

    Args:
        speed, steering, acceleration: (num_vehicles,) [m/s], [rad], [m/s2].
        crashed: (num_vehicles,) bool.
        min_speed, max_speed: each vehicle's limits [m/s] (Vehicle.MIN_SPEED, MAX_SPEED).

    Returns:
        (steering, acceleration), (num_vehicles,) each.

    Source: highway_env/vehicle/kinematics.py::Vehicle.clip_actions
    """
    steering = jnp.where(crashed, 0.0, steering)
    acceleration = jnp.where(crashed, -1.0 * speed, acceleration)
    acceleration = jnp.where(
        speed > max_speed,
        jnp.minimum(acceleration, 1.0 * (max_speed - speed)),
        jnp.where(
            speed < min_speed,
            jnp.maximum(acceleration, 1.0 * (min_speed - speed)),
            acceleration,
        ),
    )
    return steering, acceleration


@jax.named_scope("kinematics.step_kinematics")
def step_kinematics(
    vehicles: Vehicles,
    tan_steering: Array,
    acceleration: Array,
    dt: float,
    lanes_count: int,
    direction: Array,
    exact: bool = False,
    closest_lane: Callable[[Array, Array], Array] | None | bool = None,
    speed_limits: tuple[Array, Array] | None = None,
) -> Vehicles:
    """One explicit-Euler step of every vehicle, then pending impacts and the lane update.

    Args:
        vehicles: current state.
        tan_steering: (num_vehicles,) tangent of the commanded front-wheel angle (see
            `controller.steering_tangent`).
        acceleration: (num_vehicles,) commanded acceleration [m/s2].
        dt: integration step [s].
        lanes_count: number of lanes (static).
        direction: (num_vehicles, 2) (cos, sin) of the current heading.
        exact: NumPy's transcendentals (see `jaxhighway.numerics`).
        closest_lane: (position, heading) -> lane ids of a road network; None for the
            straight road of `lanes_count` lanes; False to leave the lane ids to the
            caller.
        speed_limits: (min, max) speed [m/s] per vehicle, (num_vehicles,) each, or None for
            Vehicle.MIN_SPEED and MAX_SPEED.

    Returns:
        The stepped vehicles (timer not included; see `step_timers`).

    Source: highway_env/vehicle/kinematics.py::Vehicle.step
    """
    v = vehicles
    # A crashed vehicle's zero steering angle has tangent 0.
    limits = () if speed_limits is None else speed_limits
    tan_steering, acceleration = clip_actions(
        v.speed, v.crashed, tan_steering, acceleration, *limits
    )
    if exact:
        beta = elementwise(lambda xp, t: xp.arctan(1 / 2 * t), tan_steering, exact=True)
        cos_course, sin_course = jnp.cos(v.heading + beta), jnp.sin(v.heading + beta)
        sin_beta = jnp.sin(beta)
    else:
        # beta = arctan(t / 2): cos and sin of beta and of heading + beta by identities,
        # without XLA:CPU's slow arctan/sin/cos.
        half = tan_steering / 2
        cos_beta = 1 / jnp.sqrt(1 + half * half)
        sin_beta = half * cos_beta
        cos_h, sin_h = direction[:, 0], direction[:, 1]
        cos_course = cos_h * cos_beta - sin_h * sin_beta
        sin_course = sin_h * cos_beta + cos_h * sin_beta
    velocity = v.speed[:, None] * jnp.stack([cos_course, sin_course], axis=-1)
    position = v.position + velocity * dt
    position = jnp.where(v.has_impact[:, None], position + v.impact, position)
    crashed = v.crashed | v.has_impact
    heading = v.heading + divide(v.speed * sin_beta, LENGTH / 2) * dt
    speed = v.speed + acceleration * dt
    v = v.replace(
        position=position,
        heading=heading,
        speed=speed,
        crashed=crashed,
        impact=jnp.zeros_like(v.impact),
        has_impact=jnp.zeros_like(v.has_impact),
    )
    if closest_lane is False:
        return v
    return v.replace(
        lane_index=closest_lane_index(position, heading, lanes_count, exact)
        if closest_lane is None
        else closest_lane(position, heading)
    )
