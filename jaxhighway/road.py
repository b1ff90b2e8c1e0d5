"""Straight multi-lane road geometry. Port of highway_env/road/lane.py::StraightLane and
road/road.py::RoadNetwork.straight_road_network (highway-env 1.12.1).

Lane k runs from (0, 4k) to (10000, 4k) with direction (1, 0), so its local coordinates
are exactly s = x and r = y - 4k.
"""

import jax.numpy as jnp
from jax import Array

from jaxhighway.constants import LANE_LENGTH, LANE_WIDTH, VEHICLE_LENGTH_MARGIN
from jaxhighway.utils import wrap_to_pi


def lane_center_y(lane: Array) -> Array:
    """Lateral position of lane centres [m] for integer lane ids of any shape."""
    return LANE_WIDTH * lane


def local_coordinates(position: Array, lane: Array) -> tuple[Array, Array]:
    """(s, r) of `position` (..., 2) [m] on lane ids `lane` (...,), both (...,) [m].

    Source: highway_env/road/lane.py::StraightLane.local_coordinates
    """
    x, y = position[..., 0], position[..., 1]
    return x, y - lane_center_y(lane).astype(y.dtype)


def on_lane(s: Array, r: Array, margin: float = 0.0) -> Array:
    """Whether local coordinates lie on the lane (bool, same shape).

    Source: highway_env/road/lane.py::AbstractLane.on_lane
    """
    return (jnp.abs(r) <= LANE_WIDTH / 2 + margin) & (
        (s >= -VEHICLE_LENGTH_MARGIN) & (s < LANE_LENGTH + VEHICLE_LENGTH_MARGIN)
    )


def is_reachable_from(s: Array, r: Array) -> Array:
    """Whether a lane can be targeted from local coordinates (s, r) (bool, same shape).

    Source: highway_env/road/lane.py::AbstractLane.is_reachable_from
    """
    return (jnp.abs(r) <= 2 * LANE_WIDTH) & ((s >= 0) & (s < LANE_LENGTH + VEHICLE_LENGTH_MARGIN))


def closest_lane_index(
    position: Array, heading: Array, lanes_count: int, exact: bool = False
) -> Array:
    """Lane id minimising `distance_with_heading`, first argmin on ties (int32, (...,)).

    Args:
        position: (..., 2) [m].
        heading: (...,) [rad].
        lanes_count: number of lanes (static).
        exact: NumPy's remainder in `wrap_to_pi`.

    Source: highway_env/road/road.py::RoadNetwork.get_closest_lane_index
    """
    lanes = jnp.arange(lanes_count, dtype=jnp.int32)
    s, r = local_coordinates(position[..., None, :], lanes)  # (..., num_lanes)
    angle = jnp.abs(wrap_to_pi(heading, exact))[..., None]
    dist = jnp.abs(r) + jnp.maximum(s - LANE_LENGTH, 0) + jnp.maximum(0 - s, 0) + 1.0 * angle
    return jnp.argmin(dist, axis=-1).astype(jnp.int32)


def is_on_road(position: Array, lane_index: Array) -> Array:
    """Whether vehicles are on their current (closest) lane, (...,) bool.

    Source: highway_env/vehicle/objects.py::RoadObject.on_road
    """
    s, r = local_coordinates(position, lane_index)
    return on_lane(s, r)
