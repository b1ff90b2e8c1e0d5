"""Collisions on the road networks: every vehicle pair and every (vehicle, obstacle) entry
of a frame, pre-checked, the passing ones SAT-tested (`collisions.tests_where_tested`), with
highway-env's loop order. Port of highway_env/road/road.py::Road.step and
vehicle/objects.py::RoadObject.handle_collisions (highway-env 1.12.1)."""

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxhighway.collisions import MAX_PAIR_TESTS, listed_pairs, tested_pairs, tests_where_tested
from jaxhighway.constants import DIAGONAL, OBSTACLE_SIZE
from jaxhighway.numerics import dot2
from jaxhighway.sat import polygons_intersecting, rect_corners, rectangles_intersecting
from jaxhighway.types import Vehicles

OBSTACLE_DIAGONAL = float(np.sqrt(OBSTACLE_SIZE**2 + OBSTACLE_SIZE**2))


@jax.named_scope("network_collisions.handle_all_pairs")
def handle_all_pairs(
    vehicles: Vehicles, dt: float, exact: bool = False, direction: Array | None = None
) -> Vehicles:
    """`handle_collisions` for the few vehicles of a road-network scenario: every pair
    (i < j) is pre-checked and SAT-tested at once, and the outcome is that of highway-env's
    loop in pair order without the loop: each vehicle's impact is the one of its last
    will-intersect pair, and vehicle k's pairs come in the order (0, k), ..., (k - 1, k),
    (k, k + 1), ..., (k, N - 1). An (N, N) selection replaces the unrolled loop, whose
    N (N - 1) / 2 steps made most of exit-v0's compile time.

    Source: highway_env/road/road.py::Road.step, vehicle/objects.py::
    RoadObject.handle_collisions
    """
    v = vehicles
    n = v.speed.shape[0]
    i, j = listed_pairs(n, tuple(range(n)))
    if len(i) == 0:
        return v
    inter, will, trans = tested_pairs(v, (i, j), dt, exact, direction)
    # Row k, column m: the pair of k and m, as k sees it (static layout).
    pair = np.zeros((n, n), np.int32)
    pair[i, j] = pair[j, i] = np.arange(len(i))
    first = np.zeros((n, n), bool)
    first[i, j] = True  # k is the pair's first vehicle
    other = ~np.eye(n, dtype=bool)
    order = np.where(first, n + np.arange(n)[None, :], np.arange(n)[None, :])
    hit = inter[pair] & other
    pending = will[pair] & other
    push = trans[pair] * np.where(first, 0.5, -0.5)[..., None].astype(trans.dtype)
    last = jnp.argmax(jnp.where(pending, order, -1), axis=1)
    impact = jnp.take_along_axis(push, last[:, None, None], axis=1)[:, 0]
    has = jnp.any(pending, axis=1)
    return v.replace(
        crashed=v.crashed | jnp.any(hit, axis=1),
        impact=jnp.where(has[:, None], impact, v.impact),
        has_impact=v.has_impact | has,
    )


@jax.named_scope("network_collisions.handle_obstacle_collisions")
def handle_obstacle_collisions(v: Vehicles, obstacles, dt: float, direction: Array, exact: bool):
    """Collisions of every vehicle with every static obstacle (`network_neighbours.Obstacles`),
    after the vehicle pairs: a vehicle that will intersect an obstacle gets the whole
    translation as its impact (overriding a vehicle pair's), and both crash when they
    intersect. Only the (vehicle, obstacle) pairs that pass the pre-check are SAT-tested.

    Source: highway_env/road/road.py::Road.step, vehicle/objects.py::
    RoadObject.handle_collisions
    """
    m = obstacles.position.shape[0]
    if m == 0:
        return v
    n = v.speed.shape[0]
    f = v.speed.dtype
    position = obstacles.position.astype(f)
    heading = obstacles.heading.astype(f)
    delta = position[None, :, :] - v.position[:, None, :]  # (N, M, 2)
    dist = jnp.sqrt(dot2(delta[..., 0], delta[..., 1], delta[..., 0], delta[..., 1], exact))
    tested = ~(dist > (DIAGONAL + OBSTACLE_DIAGONAL) / 2 + v.speed[:, None] * dt)
    if v.present is not None:
        tested = tested & v.present[:, None]
    displacement = v.speed[:, None] * direction * dt  # (N, 2)

    def tests(k):  # entries k = i * M + obstacle
        i, o = k // m, k % m
        if exact:
            corners = rect_corners(v.position[i], v.heading[i], exact)
            obstacle = rect_corners(position[o], heading[o], exact, OBSTACLE_SIZE, OBSTACLE_SIZE)
            return polygons_intersecting(
                corners, obstacle, displacement[i], jnp.zeros_like(displacement[i]), exact
            )
        obstacle_direction = jnp.stack([jnp.cos(heading[o]), jnp.sin(heading[o])], -1)
        return rectangles_intersecting(
            v.position[i], direction[i], position[o], obstacle_direction, displacement[i],
            jnp.zeros_like(displacement[i]), (OBSTACLE_SIZE, OBSTACLE_SIZE),
        )  # fmt: skip

    inter, will, trans = tests_where_tested(tests, tested.reshape(-1), MAX_PAIR_TESTS)
    inter, will, trans = inter.reshape(n, m), will.reshape(n, m), trans.reshape(n, m, 2)
    crashed, impact, has_impact = v.crashed, v.impact, v.has_impact
    for k in range(m):  # in road.objects order: the last obstacle's impact wins
        crashed = crashed | inter[:, k]
        impact = jnp.where(will[:, k, None], trans[:, k], impact)
        has_impact = has_impact | will[:, k]
    return v.replace(crashed=crashed, impact=impact, has_impact=has_impact)
