"""Predictive rectangle collisions. Port of highway_env/utils.py::are_polygons_intersecting and
highway_env/vehicle/objects.py::RoadObject.handle_collisions/_is_colliding
(highway-env 1.12.1)."""

import jax
import jax.numpy as jnp
from jax import Array

from jaxhighway.constants import DIAGONAL, LENGTH, WIDTH
from jaxhighway.numerics import dot2
from jaxhighway.types import Vehicles
from jaxhighway.utils import divide


def rect_corners(position: Array, heading: Array, exact: bool = False) -> Array:
    """Corners (..., 4, 2) [m] of vehicle rectangles, in highway-env's polygon order.

    `exact`: NumPy's rounding of the rotation matmul (see `jaxhighway.numerics`).

    Source: highway_env/vehicle/objects.py::RoadObject.polygon
    """
    local = jnp.array(
        [[-LENGTH / 2, -WIDTH / 2], [-LENGTH / 2, WIDTH / 2],
         [LENGTH / 2, WIDTH / 2], [LENGTH / 2, -WIDTH / 2]],
        dtype=position.dtype,
    )  # fmt: skip
    c, s = jnp.cos(heading)[..., None], jnp.sin(heading)[..., None]
    x = dot2(c, -s, local[:, 0], local[:, 1], exact) + position[..., 0:1]
    y = dot2(s, c, local[:, 0], local[:, 1], exact) + position[..., 1:2]
    return jnp.stack([x, y], axis=-1)


def _interval_distance(min_a, max_a, min_b, max_b):
    return jnp.where(min_a < min_b, min_b - max_a, min_a - max_b)


def polygons_intersecting(
    a: Array, b: Array, displacement_a: Array, displacement_b: Array, exact: bool = False
) -> tuple[Array, Array, Array]:
    """Separating-axis test of two rectangles, with A swept by its displacement.

    The 8 edge normals (A's 4 edges, then B's) are processed at once; highway-env's
    sequential "strictly smaller |distance|" update picks the first axis of minimal
    |distance|, which is an argmin. Its early break only skips updates of a translation
    that is then unused.

    Args:
        a, b: (..., 4, 2) corners [m].
        displacement_a, displacement_b: (..., 2) displacements over the frame [m].
        exact: NumPy's rounding of the `np.dot`s (see `jaxhighway.numerics`).

    Returns:
        (intersecting, will_intersect, translation): (...,) bool, (...,) bool and the
        (..., 2) minimum translation [m] that pushes A out of B (zero unless
        will_intersect).

    Source: highway_env/utils.py::are_polygons_intersecting
    """
    edges_from = jnp.concatenate([a, b], axis=-2)  # (..., 8, 2)
    edges_to = jnp.concatenate([jnp.roll(a, -1, axis=-2), jnp.roll(b, -1, axis=-2)], axis=-2)
    normal = jnp.stack(
        [-edges_to[..., 1] + edges_from[..., 1], edges_to[..., 0] - edges_from[..., 0]], -1
    )
    nx, ny = normal[..., 0], normal[..., 1]
    normal = divide(normal, jnp.sqrt(dot2(nx, ny, nx, ny, exact))[..., None])

    def project(corners, axes):  # (..., 8 axes, 4 corners)
        c, n = corners[..., None, :, :], axes[..., :, None, :]
        return dot2(c[..., 0], c[..., 1], n[..., 0], n[..., 1], exact)

    proj_a, proj_b = project(a, normal), project(b, normal)
    min_a, max_a = proj_a.min(-1), proj_a.max(-1)
    min_b, max_b = proj_b.min(-1), proj_b.max(-1)
    intersecting = ~jnp.any(_interval_distance(min_a, max_a, min_b, max_b) > 0, axis=-1)
    rel = (displacement_a - displacement_b)[..., None, :]
    vp = dot2(normal[..., 0], normal[..., 1], rel[..., 0], rel[..., 1], exact)
    min_a = jnp.where(vp < 0, min_a + vp, min_a)
    max_a = jnp.where(vp < 0, max_a, max_a + vp)
    distance = jnp.abs(_interval_distance(min_a, max_a, min_b, max_b))
    will_intersect = ~jnp.any(_interval_distance(min_a, max_a, min_b, max_b) > 0, axis=-1)
    best = jnp.argmin(distance, axis=-1)
    min_distance = jnp.take_along_axis(distance, best[..., None], axis=-1)[..., 0]
    axis = jnp.take_along_axis(normal, best[..., None, None], axis=-2)[..., 0, :]
    center = (((a[..., 0, :] + a[..., 1, :]) + a[..., 2, :]) + a[..., 3, :]) / 4 - (
        ((b[..., 0, :] + b[..., 1, :]) + b[..., 2, :]) + b[..., 3, :]
    ) / 4
    toward_a = dot2(center[..., 0], center[..., 1], axis[..., 0], axis[..., 1], exact) > 0
    axis = jnp.where(toward_a[..., None], axis, -axis)
    translation = jnp.where(will_intersect[..., None], min_distance[..., None] * axis, 0.0)
    return intersecting, will_intersect, translation


@jax.named_scope("collisions.handle_collisions")
def handle_collisions(
    vehicles: Vehicles,
    order: Array,
    dt: float,
    window: int,
    max_pairs: int,
    exact: bool = False,
) -> tuple[Vehicles, Array]:
    """Collision checks of all pairs i < j after a frame, with highway-env's loop order.

    A pair is tested if either vehicle checks collisions and it passes the spherical
    pre-check ‖p_j - p_i‖ <= diagonal + speed_i dt (the lower slot's signed speed). Only
    pairs within `window` positions of each other in x order can pass unless vehicles
    are packed densely; of the pairs that pass, up to `max_pairs` run the exact SAT test.
    The returned overflow flag is True when either bound may have dropped a pair.

    Args:
        vehicles: state after the kinematic step.
        order: (num_vehicles,) slots sorted by x (see `neighbours.resort`).
        dt: integration step [s].
        window: static number of x-order successors paired with each vehicle.
        max_pairs: static bound on SAT tests per frame.
        exact: NumPy's rounding (see `jaxhighway.numerics`).

    Returns:
        (vehicles with `crashed`, `impact`, `has_impact` updated, overflow () bool).

    Source: highway_env/vehicle/objects.py::RoadObject.handle_collisions
    """
    v = vehicles
    n = v.speed.shape[0]
    window = min(window, n - 1)
    if window < 1:
        return v, jnp.zeros((), bool)

    # 1. Candidate pairs: each sorted position p with its successors p + 1 .. p + window,
    # built from shifted slices of the sorted fields (no gathers), (window, n).
    def shifted(a, k, fill):
        return jnp.concatenate([a[k:], jnp.full((k, *a.shape[1:]), fill, a.dtype)])

    sorted_pos, sorted_speed = v.position[order], v.speed[order]
    sorted_check = v.check_collisions[order]
    xs = sorted_pos[:, 0]
    rows = []
    for k in range(1, window + 1):
        other = shifted(order, k, -1)
        lower_first = order < other
        delta = shifted(sorted_pos, k, 0) - sorted_pos
        dist = jnp.sqrt(dot2(delta[:, 0], delta[:, 1], delta[:, 0], delta[:, 1], exact))
        speed_lower = jnp.where(lower_first, sorted_speed, shifted(sorted_speed, k, 0))
        near = ~(dist > (DIAGONAL + DIAGONAL) / 2 + speed_lower * dt)
        check = sorted_check | shifted(sorted_check, k, False)
        rows.append((other >= 0) & near & check)
    tested = jnp.stack(rows)  # (window, n)
    # A pair beyond the window can pass the pre-check only if the window spans less than
    # the largest pre-check radius.
    reach = DIAGONAL + jnp.maximum(jnp.max(v.speed), 0) * dt
    span = shifted(xs, window + 1, jnp.inf) - xs
    overflow = jnp.any(~(span > reach))
    # 2. Compact the tested pairs into max_pairs slots: the q-th tested pair is the first
    # index where the running count reaches q + 1.
    flat = tested.reshape(-1)
    count = jnp.cumsum(flat.astype(jnp.int32))
    overflow = overflow | (count[-1] > max_pairs)
    pick = jnp.searchsorted(
        count,
        jnp.arange(1, max_pairs + 1, dtype=jnp.int32),
        side="left",
        method="scan_unrolled",
    )
    valid = pick < flat.shape[0]
    pick = jnp.minimum(pick, flat.shape[0] - 1)
    k, p = pick // n + 1, pick % n
    a, b = order[p], order[jnp.minimum(p + k, n - 1)]
    pi, pj = jnp.minimum(a, b), jnp.maximum(a, b)
    corners = rect_corners(v.position, v.heading, exact)
    disp = v.velocity * dt
    inter, will, trans = polygons_intersecting(corners[pi], corners[pj], disp[pi], disp[pj], exact)
    inter, will = inter & valid, will & valid
    # 3. Crashes are an OR; the impact of vehicle k comes from the last will-intersect
    # pair in loop order: the largest j > k if any, else the largest i < k.
    crashed = v.crashed.at[pi].max(inter).at[pj].max(inter)
    last_upper = jnp.full(n, -1).at[pi].max(jnp.where(will, pj, -1))
    last_lower = jnp.full(n, -1).at[pj].max(jnp.where(will, pi, -1))
    from_upper = will & (last_upper[pi] == pj)
    from_lower = will & (last_lower[pj] == pi)
    zeros = jnp.zeros_like(v.impact)
    impact_upper = zeros.at[pi].add(jnp.where(from_upper[:, None], trans / 2, 0.0))
    impact_lower = zeros.at[pj].add(jnp.where(from_lower[:, None], -trans / 2, 0.0))
    has_upper, has_lower = last_upper >= 0, last_lower >= 0
    impact = jnp.where(has_upper[:, None], impact_upper, impact_lower)
    vehicles = v.replace(
        crashed=crashed,
        impact=jnp.where((has_upper | has_lower)[:, None], impact, v.impact),
        has_impact=v.has_impact | has_upper | has_lower,
    )
    return vehicles, overflow
