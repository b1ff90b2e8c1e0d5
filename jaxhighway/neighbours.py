"""Front and rear neighbour search. Port of highway_env/road/road.py::Road.neighbour_vehicles
(highway-env 1.12.1): no distance or count limit, a 1 m on-lane margin, ties to the later
slot for the front vehicle and to the earlier slot for the rear vehicle.

Instead of highway-env's O(N) scan per query (O(N^2) per frame), vehicles are kept sorted
by (x ascending, slot descending) and each lane's nearest on-lane positions are found with
two O(N * lanes) prefix scans; every query is then a handful of gathers. In that order the
tie rules fall out exactly: the front of i is the first on-lane vehicle at or after the
start of i's run of equal x (skipping i), and the rear is the last on-lane vehicle before it.
"""

import jax
import jax.numpy as jnp
from flax import struct
from jax import Array

from jaxhighway.road import local_coordinates, on_lane


def _before(x_a: Array, slot_a: Array, x_b: Array, slot_b: Array) -> Array:
    """Whether a sorts strictly before b in (x ascending, slot descending) order."""
    return (x_a < x_b) | ((x_a == x_b) & (slot_a > slot_b))


def initial_order(x: Array) -> Array:
    """(num_vehicles,) int32 slots sorted by (x ascending, slot descending)."""
    slots = jnp.arange(x.shape[0], dtype=jnp.int32)
    return jnp.lexsort((-slots, x)).astype(jnp.int32)


def resort(x: Array, order: Array) -> Array:
    """Repair a nearly sorted `order` after vehicles moved, by odd-even transposition sweeps.

    Vehicles rarely pass each other within one frame, so this usually runs 0 or 1 sweeps;
    the loop runs until the order is exactly sorted.
    """
    n = x.shape[0]
    if n < 2:
        return order

    def unsorted(order):
        xs = x[order]
        return jnp.any(_before(xs[1:], order[1:], xs[:-1], order[:-1]))

    def sweep(order):
        for start in (0, 1):
            a, b = order[start : n - 1 : 2], order[start + 1 : n : 2]
            m = min(a.shape[0], b.shape[0])
            a, b = a[:m], b[:m]
            swap = _before(x[b], b, x[a], a)
            order = order.at[start : start + 2 * m : 2].set(jnp.where(swap, b, a))
            order = order.at[start + 1 : start + 2 * m : 2].set(jnp.where(swap, a, b))
        return order

    return jax.lax.while_loop(unsorted, sweep, order)


@struct.dataclass
class NeighbourIndex:
    """Sorted view of the vehicles for neighbour queries.

    Attributes:
        order: (num_vehicles,) slots in (x ascending, slot descending) order.
        rank: (num_vehicles,) position of each slot in `order`.
        run_start: (num_vehicles,) first position of each position's run of equal x.
        next_on: (num_lanes, num_vehicles + 1) first position >= p on each lane (N if none).
        prev_on: (num_lanes, num_vehicles) last position <= p on each lane (-1 if none).
    """

    order: Array
    rank: Array
    run_start: Array
    next_on: Array
    prev_on: Array


@jax.named_scope("neighbours.neighbour_index")
def neighbour_index(position: Array, order: Array, lanes_count: int) -> NeighbourIndex:
    """Build the sorted view from positions (num_vehicles, 2) [m] and a sorted `order`."""
    n = position.shape[0]
    pos = jnp.arange(n, dtype=jnp.int32)
    lanes = jnp.arange(lanes_count, dtype=jnp.int32)
    sorted_position = position[order]
    xs = sorted_position[:, 0]
    s, r = local_coordinates(sorted_position[None, :, :], lanes[:, None])
    on = on_lane(s, r, margin=1.0)  # (num_lanes, num_vehicles)
    new_run = jnp.concatenate([jnp.ones((1,), bool), xs[1:] != xs[:-1]])

    def forward(carry, inputs):
        prev, start = carry
        on_p, p, new = inputs
        prev = jnp.where(on_p, p, prev)
        start = jnp.where(new, p, start)
        return (prev, start), (prev, start)

    _, (prev_on, run_start) = jax.lax.scan(
        forward,
        (jnp.full((lanes_count,), -1, jnp.int32), jnp.zeros((), jnp.int32)),
        (on.T, pos, new_run),
    )

    def backward(nxt, inputs):
        on_p, p = inputs
        nxt = jnp.where(on_p, p, nxt)
        return nxt, nxt

    _, next_on = jax.lax.scan(
        backward, jnp.full((lanes_count,), n, jnp.int32), (on.T, pos), reverse=True
    )
    next_on = jnp.concatenate([next_on.T, jnp.full((lanes_count, 1), n, jnp.int32)], axis=1)
    rank = jnp.zeros(n, jnp.int32).at[order].set(pos)
    return NeighbourIndex(order, rank, run_start, next_on, prev_on.T)


@jax.named_scope("neighbours.neighbour_vehicles")
def neighbour_vehicles(index: NeighbourIndex, lane: Array) -> tuple[Array, Array]:
    """Front and rear vehicle of every vehicle i on lane `lane[i]`.

    Args:
        index: the sorted view of the current positions.
        lane: (num_vehicles,) int lane id on which vehicle i looks for neighbours (must
            be a valid lane id).

    Returns:
        (front, rear): (num_vehicles,) int32 slots, -1 where there is none. The front is
        the smallest s_j >= s_i, the rear the largest s_j < s_i, among vehicles j != i
        within 3 m of the lane centre.

    Source: highway_env/road/road.py::Road.neighbour_vehicles
    """
    n = index.order.shape[0]
    p = index.rank
    start = index.run_start[p]
    c = index.next_on[lane, start]
    c = jnp.where(c == p, index.next_on[lane, p + 1], c)
    front = jnp.where(c < n, index.order[jnp.minimum(c, n - 1)], -1)
    c = jnp.where(start > 0, index.prev_on[lane, jnp.maximum(start - 1, 0)], -1)
    rear = jnp.where(c >= 0, index.order[jnp.maximum(c, 0)], -1)
    return front, rear
