"""Kinematic bicycle model. Port of highway_env/vehicle/kinematics.py::Vehicle.step and
Vehicle.clip_actions (highway-env 1.12.1)."""

import jax
import jax.numpy as jnp
from jax import Array

from jaxhighway.constants import LENGTH, MAX_SPEED, MIN_SPEED
from jaxhighway.numerics import elementwise
from jaxhighway.road import closest_lane_index
from jaxhighway.types import Vehicles
from jaxhighway.utils import divide


def clip_actions(
    speed: Array, crashed: Array, steering: Array, acceleration: Array
) -> tuple[Array, Array]:
    """Crashed vehicles brake (a = -v) at zero steering; a is limited near MAX/MIN_SPEED.

    Args:
        speed, steering, acceleration: (num_vehicles,) [m/s], [rad], [m/s2].
        crashed: (num_vehicles,) bool.

    Returns:
        (steering, acceleration), (num_vehicles,) each.

    Source: highway_env/vehicle/kinematics.py::Vehicle.clip_actions
    """
    steering = jnp.where(crashed, 0.0, steering)
    acceleration = jnp.where(crashed, -1.0 * speed, acceleration)
    acceleration = jnp.where(
        speed > MAX_SPEED,
        jnp.minimum(acceleration, 1.0 * (MAX_SPEED - speed)),
        jnp.where(
            speed < MIN_SPEED,
            jnp.maximum(acceleration, 1.0 * (MIN_SPEED - speed)),
            acceleration,
        ),
    )
    return steering, acceleration


@jax.named_scope("kinematics.step_kinematics")
def step_kinematics(
    vehicles: Vehicles,
    steering: Array,
    acceleration: Array,
    dt: float,
    lanes_count: int,
    exact: bool = False,
) -> Vehicles:
    """One explicit-Euler step of every vehicle, then pending impacts and the lane update.

    Args:
        vehicles: current state.
        steering: (num_vehicles,) commanded front-wheel angle [rad].
        acceleration: (num_vehicles,) commanded acceleration [m/s2].
        dt: integration step [s].
        lanes_count: number of lanes (static).
        exact: NumPy's transcendentals (see `jaxhighway.numerics`).

    Returns:
        The stepped vehicles (timer not included; see `step_timers`).

    Source: highway_env/vehicle/kinematics.py::Vehicle.step
    """
    v = vehicles
    steering, acceleration = clip_actions(v.speed, v.crashed, steering, acceleration)
    beta = elementwise(lambda xp, s: xp.arctan(1 / 2 * xp.tan(s)), steering, exact=exact)
    velocity = v.speed[:, None] * jnp.stack(
        [jnp.cos(v.heading + beta), jnp.sin(v.heading + beta)], axis=-1
    )
    position = v.position + velocity * dt
    position = jnp.where(v.has_impact[:, None], position + v.impact, position)
    crashed = v.crashed | v.has_impact
    heading = v.heading + divide(v.speed * jnp.sin(beta), LENGTH / 2) * dt
    speed = v.speed + acceleration * dt
    return v.replace(
        position=position,
        heading=heading,
        speed=speed,
        crashed=crashed,
        impact=jnp.zeros_like(v.impact),
        has_impact=jnp.zeros_like(v.has_impact),
        lane_index=closest_lane_index(position, heading, lanes_count),
    )
