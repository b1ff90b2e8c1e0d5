"""Front and rear neighbour search. Port of highway_env/road/road.py::Road.neighbour_vehicles
(highway-env 1.12.1): no distance or count limit, a 1 m on-lane margin, ties to the later
slot for the front vehicle and to the earlier slot for the rear vehicle."""

import jax
import jax.numpy as jnp
from jax import Array

from jaxhighway.road import local_coordinates, on_lane


@jax.named_scope("neighbours.neighbour_vehicles")
def neighbour_vehicles(position: Array, lane: Array) -> tuple[Array, Array]:
    """Front and rear vehicle of every vehicle i on lane `lane[i]`.

    Args:
        position: (num_vehicles, 2) [m].
        lane: (num_vehicles,) int lane id on which vehicle i looks for neighbours.

    Returns:
        (front, rear): (num_vehicles,) int32 slots, -1 where there is none. The front is
        the smallest s_j >= s_i, the rear the largest s_j < s_i, among vehicles j != i
        within 3 m of the lane centre.

    Source: highway_env/road/road.py::Road.neighbour_vehicles
    """
    n = position.shape[0]
    slots = jnp.arange(n, dtype=jnp.int32)
    s = position[:, 0]
    # (num_vehicles, num_vehicles): candidate j's coordinates on vehicle i's query lane.
    s_j, r_j = local_coordinates(position[None, :, :], lane[:, None])
    candidate = on_lane(s_j, r_j, margin=1.0) & (slots[:, None] != slots[None, :])
    ahead = candidate & (s[:, None] <= s_j)
    behind = candidate & (s_j < s[:, None])
    s_front = jnp.min(jnp.where(ahead, s_j, jnp.inf), axis=1)
    s_rear = jnp.max(jnp.where(behind, s_j, -jnp.inf), axis=1)
    front = jnp.max(jnp.where(ahead & (s_j == s_front[:, None]), slots, -1), axis=1)
    rear = jnp.min(jnp.where(behind & (s_j == s_rear[:, None]), slots, n), axis=1)
    return front, jnp.where(rear == n, -1, rear)
