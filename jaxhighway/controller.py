"""Low-level lane and speed controllers, MDP speed grid. Port of
highway_env/vehicle/controller.py::ControlledVehicle and MDPVehicle (highway-env 1.12.1)."""

import math

import jax.numpy as jnp
from jax import Array

from jaxhighway import trig
from jaxhighway.constants import (
    KP_A,
    KP_HEADING,
    KP_LATERAL,
    LENGTH,
    MAX_STEERING_ANGLE,
)
from jaxhighway.numerics import arcsin, elementwise
from jaxhighway.road import local_coordinates
from jaxhighway.utils import divide, not_zero, wrap_to_pi


def slip_sine(
    lateral: Array,
    lane_future_heading: Array | float,
    heading: Array,
    speed: Array,
    exact: bool = False,
) -> Array:
    """sin of the slip angle that tracks a lane centre, in [-1, 1] (...,).

    Args:
        lateral: (...,) lateral coordinate r on the target lane [m].
        lane_future_heading: (...,) target lane heading at s + speed TAU_PURSUIT [rad].
        heading, speed: (...,) [rad], [m/s].
        exact: NumPy's transcendentals.

    Source: highway_env/vehicle/controller.py::ControlledVehicle.steering_control
    """
    lateral_speed_command = -KP_LATERAL * lateral
    sine_command = jnp.clip(lateral_speed_command / not_zero(speed), -1, 1)
    # XLA:CPU's arcsin costs ~15 ns per element; the polynomial one ~1 ns.
    heading_command = arcsin(sine_command, exact) if exact else trig.arcsin(sine_command)
    heading_ref = lane_future_heading + jnp.clip(heading_command, -jnp.pi / 4, jnp.pi / 4)
    heading_rate_command = KP_HEADING * wrap_to_pi(heading_ref - heading, exact)
    return jnp.clip(LENGTH / 2 / not_zero(speed) * heading_rate_command, -1, 1)


def _slip_sine(
    position: Array, heading: Array, speed: Array, target_lane: Array, exact: bool
) -> Array:
    """`slip_sine` towards the centre of straight-road lane `target_lane`."""
    _, r = local_coordinates(position, target_lane)
    # Straight lanes: heading_at(s + speed * TAU_PURSUIT) is 0 wherever the pursuit point is.
    return slip_sine(r, 0.0, heading, speed, exact)


def steering_control(
    position: Array, heading: Array, speed: Array, target_lane: Array, exact: bool = False
) -> Array:
    """Steering angle [rad] that tracks the centre of `target_lane`, clipped to +-pi/3.

    Args:
        position: (..., 2) [m]; heading, speed: (...,) [rad], [m/s].
        target_lane: (...,) int lane ids.
        exact: NumPy's transcendentals (see `jaxhighway.numerics`).

    Source: highway_env/vehicle/controller.py::ControlledVehicle.steering_control
    """
    slip_sine = _slip_sine(position, heading, speed, target_lane, exact)
    # slip angle = arcsin(slip_sine); steering angle = arctan(2 tan(slip angle)).
    steering_angle = elementwise(
        lambda xp, x: xp.arctan(2 * xp.tan(xp.arcsin(x))), slip_sine, exact=exact
    )
    return jnp.clip(steering_angle, -MAX_STEERING_ANGLE, MAX_STEERING_ANGLE)


def steering_tangent(
    position: Array, heading: Array, speed: Array, target_lane: Array, exact: bool = False
) -> Array:
    """tan of `steering_control`'s angle, which is all the bicycle model uses (...,).

    With `exact`, NumPy's tan of the clipped angle (bitwise what highway-env's
    `np.tan(delta_f)` sees). Otherwise tan(arctan(2 tan(arcsin x))) = 2x / sqrt(1 - x^2),
    clipped to +-tan(pi/3): no transcendental, where XLA:CPU's tan, arctan and arcsin
    cost ~20x an exp (about 1.5 ms per frame at 1024 envs x 51 vehicles).
    """
    return tangent_of_slip(_slip_sine(position, heading, speed, target_lane, exact), exact)


def tangent_of_slip(x: Array, exact: bool = False) -> Array:
    """tan of the steering angle arctan(2 tan(arcsin x)) clipped to +-pi/3, for slip sines x
    (`slip_sine`); see `steering_tangent`."""
    if exact:
        limit = MAX_STEERING_ANGLE
        return elementwise(
            lambda xp, x: xp.tan(xp.clip(xp.arctan(2 * xp.tan(xp.arcsin(x))), -limit, limit)),
            x,
            exact=True,
        )
    limit = math.tan(MAX_STEERING_ANGLE)
    # |x| = 1 gives +-inf, which the clip maps to the limit.
    return jnp.clip(2 * x / jnp.sqrt(1 - x * x), -limit, limit)


def speed_control(speed: Array, target_speed: Array) -> Array:
    """Proportional speed controller [m/s2] (no clip, as highway-env).

    Source: highway_env/vehicle/controller.py::ControlledVehicle.speed_control
    """
    return KP_A * (target_speed - speed)


def speed_to_index(speed: Array, target_speeds: Array) -> Array:
    """Index of the closest target speed on a uniform grid, round-half-to-even (int32).

    Args:
        speed: (...,) [m/s].
        target_speeds: (num_target_speeds,) [m/s].

    Source: highway_env/vehicle/controller.py::MDPVehicle.speed_to_index
    """
    n = target_speeds.shape[-1]
    x = divide(speed - target_speeds[0], target_speeds[-1] - target_speeds[0])
    return jnp.clip(jnp.round(x * (n - 1)), 0, n - 1).astype(jnp.int32)
