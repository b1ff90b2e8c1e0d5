"""Front and rear neighbour search. Port of highway_env/road/road.py::Road.neighbour_vehicles
(highway-env 1.12.1): no distance or count limit, a 1 m on-lane margin, ties to the later
slot for the front vehicle and to the earlier slot for the rear vehicle.

Instead of highway-env's O(N) scan per query (O(N^2) per frame), the vehicles are kept
sorted by (x ascending, slot descending) and each lane's front and rear vehicle of every
sorted position is found with two O(N * lanes) prefix scans and scattered back to slot
order, packed in one row per vehicle; a query is then a select among the lanes.
In that order the tie rules fall out exactly: the front of p is the first on-lane vehicle
at or after the start of p's run of equal x (skipping p), and the rear is the last
on-lane vehicle before it. XLA:CPU's gathers cost ~4 ns per index whatever the row width,
so the code gathers few indices with wide rows.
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
    the loop runs until the order is exactly sorted. The sorted positions move with the
    slots, so x is gathered once.
    """
    n = x.shape[0]
    if n < 2:
        return order
    parity = jnp.arange(n - 1) % 2

    def unsorted(carry):
        xs, order = carry
        return jnp.any(_before(xs[1:], order[1:], xs[:-1], order[:-1]))

    def sweep(carry):
        for start in (0, 1):
            xs, order = carry
            swap = _before(xs[1:], order[1:], xs[:-1], order[:-1]) & (parity == start)
            take_next = jnp.concatenate([swap, jnp.zeros((1,), bool)])  # p <- p + 1
            take_prev = jnp.concatenate([jnp.zeros((1,), bool), swap])  # p + 1 <- p

            def move(a, take_next=take_next, take_prev=take_prev):
                nxt = jnp.concatenate([a[1:], a[-1:]])
                prv = jnp.concatenate([a[:1], a[:-1]])
                return jnp.where(take_next, nxt, jnp.where(take_prev, prv, a))

            carry = (move(xs), move(order))
        return carry

    _, order = jax.lax.while_loop(unsorted, sweep, (x[order], order))
    return order


@jax.named_scope("neighbours.lane_neighbours")
def lane_neighbours(position: Array, lanes_count: int) -> tuple[Array, Array]:
    """Front and rear vehicle of every sorted vehicle on every lane.

    Args:
        position: (num_vehicles, 2) [m], sorted by (x ascending, slot descending).
        lanes_count: number of lanes (static).

    Returns:
        (front, rear): (num_vehicles, lanes_count) int32 sorted positions, front[p, l]
        = num_vehicles and rear[p, l] = -1 where there is none. The front is the
        smallest s_q >= s_p, the rear the largest s_q < s_p, among vehicles q != p
        within 3 m of lane l's centre, with highway-env's tie rules.

    Source: highway_env/road/road.py::Road.neighbour_vehicles
    """
    n = position.shape[0]
    pos = jnp.arange(n, dtype=jnp.int32)
    lanes = jnp.arange(lanes_count, dtype=jnp.int32)
    s, r = local_coordinates(position[None, :, :], lanes[:, None])
    on = on_lane(s, r, margin=1.0).T  # (num_vehicles, num_lanes)
    xs = position[:, 0]
    new_run = jnp.concatenate([jnp.ones((1,), bool), xs[1:] != xs[:-1]])

    def backward(nxt, inputs):
        on_p, p = inputs
        nxt = jnp.where(on_p, p, nxt)
        return nxt, nxt

    # next_on[p, l]: first on-lane position >= p.
    _, next_on = jax.lax.scan(
        backward, jnp.full((lanes_count,), n, jnp.int32), (on, pos), reverse=True
    )

    def forward(carry, inputs):
        prev, front, rear = carry
        on_p, p, new, next_p = inputs
        # At the start of a run of equal x, its first on-lane position and the last
        # on-lane position before it.
        front = jnp.where(new, next_p, front)
        rear = jnp.where(new, prev, rear)
        prev = jnp.where(on_p, p, prev)
        return (prev, front, rear), (front, rear)

    minus_one = jnp.full((lanes_count,), -1, jnp.int32)
    _, (front, rear) = jax.lax.scan(
        forward, (minus_one, minus_one, minus_one), (on, pos, new_run, next_on)
    )
    next_after = jnp.concatenate([next_on[1:], jnp.full((1, lanes_count), n, jnp.int32)])
    front = jnp.where(front == pos[:, None], next_after, front)
    return front, rear


@struct.dataclass
class NeighbourIndex:
    """Front and rear vehicles of every vehicle on every lane, for queries.

    Attributes:
        order: (num_vehicles,) slots in (x ascending, slot descending) order.
        packed: (num_vehicles, num_lanes) int32, (front << 16) | (rear + 1) of each
            slot, as sorted positions (see `lane_neighbours`).
    """

    order: Array
    packed: Array


def neighbour_index(position: Array, order: Array, lanes_count: int) -> NeighbourIndex:
    """Build the index from positions (num_vehicles, 2) [m] and a sorted `order`."""
    n = position.shape[0]
    if n >= 2**15:
        raise ValueError(f"num_vehicles must be < 32768 for the packed index, got {n}")
    front, rear = lane_neighbours(position[order], lanes_count)
    # Scattered back to slot order in one go (row width is nearly free on XLA:CPU).
    packed = jnp.zeros((n, lanes_count), jnp.int32).at[order].set((front << 16) | (rear + 1))
    return NeighbourIndex(order, packed)


@jax.named_scope("neighbours.neighbour_positions")
def neighbour_positions(index: NeighbourIndex, lane: Array) -> tuple[Array, Array]:
    """Sorted positions of the front and rear vehicle of every vehicle i on `lane[..., i]`.

    Args:
        index: the index of the current positions.
        lane: (..., num_vehicles) int lane ids (must be valid).

    Returns:
        (front, rear): (..., num_vehicles) int32 positions in `index.order`, front =
        num_vehicles and rear = -1 where there is none.
    """
    packed = jnp.broadcast_to(index.packed[:, 0], lane.shape)
    for k in range(1, index.packed.shape[1]):
        packed = jnp.where(lane == k, index.packed[:, k], packed)
    return packed >> 16, (packed & 0xFFFF) - 1


def neighbour_vehicles(position: Array, lane: Array, lanes_count: int) -> tuple[Array, Array]:
    """Front and rear vehicle of every vehicle i on lane `lane[..., i]`, as slots.

    Args:
        position: (num_vehicles, 2) [m].
        lane: (..., num_vehicles) int lane ids (must be valid).
        lanes_count: number of lanes (static).

    Returns:
        (front, rear): (..., num_vehicles) int32 slots, -1 where there is none.

    Source: highway_env/road/road.py::Road.neighbour_vehicles
    """
    n = position.shape[0]
    index = neighbour_index(position, initial_order(position[:, 0]), lanes_count)
    front, rear = neighbour_positions(index, lane)
    front = jnp.where(front < n, index.order[jnp.minimum(front, n - 1)], -1)
    rear = jnp.where(rear >= 0, index.order[jnp.maximum(rear, 0)], -1)
    return front, rear
