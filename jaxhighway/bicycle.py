"""ContinuousAction's `dynamical=True`: the controlled vehicles are highway-env's
BicycleVehicle, a dynamical bicycle model with tyre friction and slip, integrated with
RK4 each frame. Port of highway_env/vehicle/dynamics.py::BicycleVehicle and rk4
(highway-env 1.12.1).

State beyond a kinematic Vehicle's: the lateral speed v_y [m/s] (body frame) and the yaw
rate r [rad/s] (`BicycleState`). Two details of highway-env kept because they change
trajectories: `clip_actions` clips the steering to [-pi/2, pi/2] and the yaw rate to
+-2 pi rad/s (in the state, before integrating), and `step` never applies a collision
impact (it overrides Vehicle.step, which does): a BicycleVehicle only crashes by
intersecting another object, and its pending impact stays pending.

Bit-exact mode runs the integration in NumPy on the host, vehicle by vehicle, with
highway-env's own expressions (its 2 x 2 matmul included).
"""

import jax.numpy as jnp
import numpy as np
from flax import struct
from jax import Array

from jaxhighway.constants import LENGTH, WIDTH
from jaxhighway.numerics import numpy_on_host
from jaxhighway.types import Vehicles

MASS = 1.0  # [kg]
LENGTH_A = LENGTH / 2  # [m] centre of mass to front axle
LENGTH_B = LENGTH / 2  # [m] centre of mass to rear axle
INERTIA_Z = 1 / 12 * MASS * (LENGTH**2 + WIDTH**2)  # [kg m2]
FRICTION_FRONT = 15.0 * MASS  # [N]
FRICTION_REAR = 15.0 * MASS  # [N]
MAX_ANGULAR_SPEED = 2 * np.pi  # [rad/s]
MAX_STEERING = np.pi / 2  # [rad] clip_actions' bound (the linearisation's)


@struct.dataclass
class BicycleState:
    """The BicycleVehicle state beyond position, heading and speed, (num_vehicles,) each
    (0 for the vehicles that are not BicycleVehicles).

    Attributes:
        lateral_speed: [m/s] body-frame lateral speed.
        yaw_rate: [rad/s].
    """

    lateral_speed: Array
    yaw_rate: Array

    @staticmethod
    def zeros(num_vehicles: int, dtype) -> "BicycleState":
        return BicycleState(jnp.zeros(num_vehicles, dtype), jnp.zeros(num_vehicles, dtype))


def derivative(heading, speed, lateral_speed, yaw_rate, steering, acceleration):
    """d/dt of (x, y, heading, speed, lateral speed, yaw rate), each (...,).

    Source: highway_env/vehicle/dynamics.py::BicycleVehicle.derivative_func (Rajamani,
    Vehicle Dynamics and Control, 2.21-2.28)
    """
    theta_vf = jnp.arctan2(lateral_speed + LENGTH_A * yaw_rate, speed)
    theta_vr = jnp.arctan2(lateral_speed - LENGTH_B * yaw_rate, speed)
    f_yf = 2 * FRICTION_FRONT * (steering - theta_vf)
    f_yr = 2 * FRICTION_REAR * (0 - theta_vr)
    slow = jnp.abs(speed) < 1  # low-speed dynamics: damped lateral speed and yaw rate
    f_yf = jnp.where(slow, -MASS * lateral_speed - INERTIA_Z / LENGTH_A * yaw_rate, f_yf)
    f_yr = jnp.where(slow, -MASS * lateral_speed + INERTIA_Z / LENGTH_A * yaw_rate, f_yr)
    d_lateral_speed = 1 / MASS * (f_yf + f_yr) - yaw_rate * speed
    d_yaw_rate = 1 / INERTIA_Z * (LENGTH_A * f_yf - LENGTH_B * f_yr)
    c, s = jnp.cos(heading), jnp.sin(heading)
    return (c * speed + -s * lateral_speed, s * speed + c * lateral_speed, yaw_rate,
            acceleration, d_lateral_speed, d_yaw_rate)  # fmt: skip


def rk4(state: tuple[Array, ...], steering: Array, acceleration: Array, dt: float):
    """One RK4 step of the bicycle state (x, y, heading, speed, v_y, r), (...,) each.

    Source: highway_env/vehicle/dynamics.py::rk4
    """

    def f(x):
        return derivative(*x[2:], steering, acceleration)

    def add(x, k, h):
        return tuple(a + b * h for a, b in zip(x, k, strict=True))

    f1 = f(state)
    f2 = f(add(state, f1, dt / 2))
    f3 = f(add(state, f2, dt / 2))
    f4 = f(add(state, f3, dt))
    return tuple(x + (dt / 6) * (k1 + (2 * k2) + (2 * k3) + k4)
                 for x, k1, k2, k3, k4 in zip(state, f1, f2, f3, f4, strict=True))  # fmt: skip


def _rk4_numpy(dt, x, y, heading, speed, lateral_speed, yaw_rate, steering, acceleration):
    """`rk4` as highway-env runs it, vehicle by vehicle on (6, 1) NumPy states (host
    side): the new state (..., 6) of arrays (...,)."""

    def derivative_func(state, delta_f, acc):
        heading, speed, lateral_speed, yaw_rate = state[2:, 0]
        theta_vf = np.arctan2(lateral_speed + LENGTH_A * yaw_rate, speed)
        theta_vr = np.arctan2(lateral_speed - LENGTH_B * yaw_rate, speed)
        f_yf = 2 * FRICTION_FRONT * (delta_f - theta_vf)
        f_yr = 2 * FRICTION_REAR * (0 - theta_vr)
        if abs(speed) < 1:
            f_yf = -MASS * lateral_speed - INERTIA_Z / LENGTH_A * yaw_rate
            f_yr = -MASS * lateral_speed + INERTIA_Z / LENGTH_A * yaw_rate
        d_lateral_speed = 1 / MASS * (f_yf + f_yr) - yaw_rate * speed
        d_yaw_rate = 1 / INERTIA_Z * (LENGTH_A * f_yf - LENGTH_B * f_yr)
        c, s = np.cos(heading), np.sin(heading)
        rotation = np.array(((c, -s), (s, c)))
        velocity = rotation @ np.array([speed, lateral_speed])
        return np.array([[velocity[0]], [velocity[1]], [yaw_rate], [acc], [d_lateral_speed],
                         [d_yaw_rate]])  # fmt: skip

    columns = [np.asarray(a, np.float64).reshape(-1) for a in
               (x, y, heading, speed, lateral_speed, yaw_rate, steering, acceleration)]  # fmt: skip
    out = np.empty((columns[0].size, 6))
    for i in range(columns[0].size):
        state = np.array([[c[i]] for c in columns[:6]])
        delta_f, acc = float(columns[6][i]), float(columns[7][i])
        f1 = derivative_func(state, delta_f, acc)
        f2 = derivative_func(state + (f1 * (dt / 2)), delta_f, acc)
        f3 = derivative_func(state + (f2 * (dt / 2)), delta_f, acc)
        f4 = derivative_func(state + (f3 * dt), delta_f, acc)
        out[i] = (state + (dt / 6) * (f1 + (2 * f2) + (2 * f3) + f4))[:, 0]
    return out.reshape(*np.shape(x), 6)


def step_bicycles(before: Vehicles, after: Vehicles, slots, steering: Array,
                  acceleration: Array, dt: float, exact: bool) -> Vehicles:  # fmt: skip
    """`after` (every vehicle stepped as a kinematic Vehicle) with the BicycleVehicles at
    `slots` stepped by `BicycleVehicle.step` from `before` instead; lanes not updated.

    Args:
        before: the vehicles at the start of the frame (with `dynamics`).
        after: the same after `kinematics.step_kinematics`.
        slots: (K,) the BicycleVehicles' slots.
        steering: (K,) commanded steering angles [rad] (before clip_actions).
        acceleration: (K,) accelerations [m/s2] after clip_actions (`clip_command`).
        dt: [s]; exact: NumPy's rounding, on the host.

    Source: highway_env/vehicle/dynamics.py::BicycleVehicle.step, clip_actions
    """
    b = before
    dyn = b.dynamics
    crashed = b.crashed[slots]
    steering = jnp.clip(jnp.where(crashed, 0.0, steering), -MAX_STEERING, MAX_STEERING)
    yaw_rate = jnp.clip(dyn.yaw_rate[slots], -MAX_ANGULAR_SPEED, MAX_ANGULAR_SPEED)
    args = (b.position[slots], b.heading[slots], b.speed[slots], dyn.lateral_speed[slots],
            yaw_rate, steering, acceleration.astype(b.speed.dtype))  # fmt: skip
    position, heading, speed, lateral_speed, yaw_rate, steering, acceleration = args
    state = (position[:, 0], position[:, 1], heading, speed, lateral_speed, yaw_rate)
    if exact:  # one host round trip: the six new components (..., 6)
        new = numpy_on_host(lambda *a: _rk4_numpy(dt, *a), *state, steering,
                                 acceleration, out_suffix=(6,))  # fmt: skip
        x, y, heading, speed, lateral_speed, yaw_rate = (new[..., k] for k in range(6))
    else:
        x, y, heading, speed, lateral_speed, yaw_rate = rk4(state, steering, acceleration, dt)
    return after.replace(
        position=after.position.at[slots].set(jnp.stack([x, y], -1)),
        heading=after.heading.at[slots].set(heading),
        speed=after.speed.at[slots].set(speed),
        # BicycleVehicle.step applies no impact: it stays pending, and no crash from it.
        crashed=after.crashed.at[slots].set(crashed),
        impact=after.impact.at[slots].set(b.impact[slots]),
        has_impact=after.has_impact.at[slots].set(b.has_impact[slots]),
        dynamics=BicycleState(
            lateral_speed=dyn.lateral_speed.at[slots].set(lateral_speed),
            yaw_rate=dyn.yaw_rate.at[slots].set(yaw_rate),
        ),
    )
