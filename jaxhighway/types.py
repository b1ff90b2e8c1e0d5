"""State pytrees. Fixed vehicle slots in highway-env's `road.vehicles` order.

Lane indices are lane ids on the single straight segment ("0", "1", k): lane k is centred
at y = 4k, lane 0 is the leftmost (smallest y).
"""

from typing import Any

import chex
import jax.numpy as jnp
from flax import struct
from jax import Array


@struct.dataclass
class Vehicles:
    """Per-vehicle state, shape (num_vehicles, ...) in `road.vehicles` order.

    Attributes:
        position: (num_vehicles, 2) [m].
        heading: (num_vehicles,) [rad], never wrapped.
        speed: (num_vehicles,) [m/s].
        lane_index: (num_vehicles,) int32, the closest lane.
        target_lane_index: (num_vehicles,) int32.
        target_speed: (num_vehicles,) [m/s].
        speed_index: (num_vehicles,) int32, MDPVehicle speed index (0 for traffic).
        timer: (num_vehicles,) [s], IDM lane-change timer (unused for controlled).
        delta: (num_vehicles,) IDM acceleration exponent, drawn per vehicle at reset.
        crashed: (num_vehicles,) bool, sticky.
        impact: (num_vehicles, 2) [m], pending collision push applied on the next frame.
        has_impact: (num_vehicles,) bool, whether `impact` is pending.
        check_collisions: (num_vehicles,) bool.
        is_controlled: (num_vehicles,) bool, MDPVehicle (True) or IDMVehicle (False).
        route: the planned routes (`jaxhighway.routes.Route`), or None on roads where
            no vehicle has one (the highway, merge).
        present: (num_vehicles,) bool, or None where every slot holds a vehicle. Where
            a spawn may place fewer vehicles than slots (highway-env's generic scenarios
            give up on a vehicle after 10 tries), the placed ones come first in
            `road.vehicles` order and the absent slots last: an absent vehicle stands
            still and is no one's neighbour, collides with nothing, is neither observed
            nor drawn.
        behavior: each vehicle's traffic model (`jaxhighway.behaviors.Behavior`), or
            None where all traffic is IDMVehicle with the params' constants.
        dynamics: the BicycleVehicles' lateral speed and yaw rate
            (`jaxhighway.bicycle.BicycleState`, ContinuousAction's `dynamical`), or None.
    """

    position: Array
    heading: Array
    speed: Array
    lane_index: Array
    target_lane_index: Array
    target_speed: Array
    speed_index: Array
    timer: Array
    delta: Array
    crashed: Array
    impact: Array
    has_impact: Array
    check_collisions: Array
    is_controlled: Array
    route: Any = None
    present: Array | None = None
    behavior: Any = None
    dynamics: Any = None

    @property
    def direction(self) -> Array:
        """(num_vehicles, 2) unit heading vector."""
        return jnp.stack([jnp.cos(self.heading), jnp.sin(self.heading)], axis=-1)

    @property
    def velocity(self) -> Array:
        """(num_vehicles, 2) [m/s], speed along the heading (no slip angle, as highway-env)."""
        return self.speed[..., None] * self.direction

    def validate(self) -> None:
        """Check shapes and dtypes (run outside jit, in tests and parity)."""
        n = self.speed.shape[-1]
        chex.assert_shape([self.position, self.impact], (*self.speed.shape, 2))
        chex.assert_equal_shape(
            [self.heading, self.speed, self.lane_index, self.target_lane_index,
             self.target_speed, self.speed_index, self.timer, self.delta, self.crashed,
             self.has_impact, self.check_collisions, self.is_controlled]
        )  # fmt: skip
        chex.assert_type([self.lane_index, self.target_lane_index, self.speed_index], jnp.int32)
        chex.assert_type(
            [self.crashed, self.has_impact, self.check_collisions, self.is_controlled],
            bool,
        )
        if self.present is not None:
            chex.assert_equal_shape([self.speed, self.present])
            chex.assert_type(self.present, bool)
        if self.behavior is not None:
            b = self.behavior
            chex.assert_equal_shape([self.speed, b.kind, b.time_wanted, b.lane_change_min_acc_gain])
            chex.assert_shape(b.acceleration, (*self.speed.shape, 3))
            chex.assert_shape(b.steering, (*self.speed.shape, 2))
            chex.assert_type(b.kind, jnp.int32)
        assert n >= 1


@struct.dataclass
class EnvState:
    """Environment state.

    Attributes:
        vehicles: all vehicles, controlled ones interleaved with their traffic.
        time: () [s], advanced by 1/policy_frequency before each env step's simulation.
        steps: () int32, integration frames since reset.
    """

    vehicles: Vehicles
    time: Array
    steps: Array
