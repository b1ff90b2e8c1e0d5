"""Vehicles placed on a road network at reset, as highway-env's constructors place them.
Port of highway_env/vehicle/kinematics.py::Vehicle.__init__/make_on_lane,
vehicle/controller.py::ControlledVehicle/MDPVehicle.__init__ and vehicle/behavior.py::
IDMVehicle.__init__ (highway-env 1.12.1)."""

import jax.numpy as jnp
from jax import Array

from jaxhighway.controller import speed_to_index
from jaxhighway.lanes import closest_lane, position_at
from jaxhighway.types import Vehicles
from jaxhighway.utils import float_dtype


def place_vehicles(
    env, params, spawn_lane: Array, s: Array, speed: Array, heading: Array,
    target_speed: Array, delta: Array, destination: Array | None = None,
) -> Vehicles:  # fmt: skip
    """The vehicles of an episode, the env's K controlled vehicles first.

    Each vehicle starts at (s, 0) on its spawn lane with its heading and speed; its lane
    is the closest one (`get_closest_lane_index`), also its target lane. Controlled
    vehicles (MDPVehicle) snap their target speed to the speed grid; IDM vehicles keep
    `target_speed`, their exponent `delta` and the timer highway-env derives from their
    position. With `destination`, each vehicle plans its route from its lane
    (`plan_route_to`, the env's `route_table`).

    Args:
        env: the `NetworkEnv` (K = `env.num_agents`, `bit_exact`).
        params: its `NetworkParams`.
        spawn_lane: (N,) int lane ids; s: (N,) [m]; speed: (N,) [m/s]; heading: (N,)
            [rad]; target_speed: (N,) [m/s] (IDM vehicles); delta: (N,) IDM exponents;
            destination: (N,) int indices into the route table's destinations.
    """
    f = float_dtype()
    exact = env.bit_exact
    s = s.astype(f)
    position = position_at(params.lanes.take(spawn_lane), s, jnp.zeros_like(s), exact)
    heading = heading.astype(f)
    lane = closest_lane(params.lanes, position, heading, exact)
    n = speed.shape[0]
    is_controlled = jnp.arange(n) < env.num_agents
    mdp_index = speed_to_index(speed, params.target_speeds)
    target = jnp.where(is_controlled, params.target_speeds[mdp_index], target_speed)
    timer = jnp.mod((position[:, 0] + position[:, 1]) * jnp.pi, params.mobil.lane_change_delay)
    return Vehicles(
        position=position,
        heading=heading,
        speed=speed.astype(f),
        lane_index=lane,
        target_lane_index=lane,
        target_speed=target.astype(f),
        speed_index=jnp.where(is_controlled, mdp_index, 0).astype(jnp.int32),
        timer=jnp.where(is_controlled, 0.0, timer).astype(f),
        delta=jnp.where(is_controlled, 0.0, delta).astype(f),
        crashed=jnp.zeros(n, bool),
        impact=jnp.zeros((n, 2), f),
        has_impact=jnp.zeros(n, bool),
        check_collisions=jnp.ones(n, bool),
        is_controlled=is_controlled,
        route=None if destination is None else env.route_table.plan(lane, destination),
    )
