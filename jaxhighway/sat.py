"""Separating-axis test of two vehicle rectangles, one of them swept over a frame. Port of
highway_env/utils.py::are_polygons_intersecting and highway_env/vehicle/objects.py::
RoadObject.polygon (highway-env 1.12.1)."""

import jax.numpy as jnp
from jax import Array

from jaxhighway.constants import LENGTH, WIDTH
from jaxhighway.numerics import dot2
from jaxhighway.utils import divide


def rect_corners(
    position: Array,
    heading: Array,
    exact: bool = False,
    length: float = LENGTH,
    width: float = WIDTH,
) -> Array:
    """Corners (..., 4, 2) [m] of rectangles (vehicles by default, 5 x 2 m; obstacles are
    2 x 2 m), in highway-env's polygon order.

    `exact`: NumPy's rounding of the rotation matmul (see `jaxhighway.numerics`).

    Source: highway_env/vehicle/objects.py::RoadObject.polygon
    """
    local = jnp.array(
        [[-length / 2, -width / 2], [-length / 2, width / 2],
         [length / 2, width / 2], [length / 2, -width / 2]],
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


def rectangles_intersecting(
    position_a: Array,
    direction_a: Array,
    position_b: Array,
    direction_b: Array,
    displacement_a: Array,
    displacement_b: Array,
    size_b: tuple[float, float] = (LENGTH, WIDTH),
) -> tuple[Array, Array, Array]:
    """`polygons_intersecting` of a vehicle rectangle A and a rectangle B (a vehicle, or
    an obstacle with `size_b` = (2, 2) m), from centres and headings.

    The same separating-axis test on the same 8 signed edge normals in the same order
    (A's -u, w, u, -w, then B's, with u the heading and w its left normal), but each
    rectangle's projection is its centre's projection +- its half extent, so it costs
    a few multiplies per axis instead of 8 corner dot products and min/max reductions.
    It rounds differently from highway-env's corner arithmetic, so it is not used with
    `bit_exact`.

    Args:
        position_a, position_b: (..., 2) centres [m].
        direction_a, direction_b: (..., 2) unit headings (cos, sin).
        displacement_a, displacement_b: (..., 2) displacements over the frame [m].
        size_b: B's (length, width) [m].

    Returns:
        (intersecting, will_intersect, translation) as `polygons_intersecting`.

    Source: highway_env/utils.py::are_polygons_intersecting
    """
    half_length, half_width = LENGTH / 2, WIDTH / 2
    half_length_b, half_width_b = size_b[0] / 2, size_b[1] / 2
    ua, ub = direction_a, direction_b
    wa = jnp.stack([-ua[..., 1], ua[..., 0]], -1)
    wb = jnp.stack([-ub[..., 1], ub[..., 0]], -1)
    cos_d = jnp.abs(ua[..., 0] * ub[..., 0] + ua[..., 1] * ub[..., 1])
    sin_d = jnp.abs(ua[..., 0] * ub[..., 1] - ua[..., 1] * ub[..., 0])
    along = half_length * cos_d + half_width * sin_d  # A's extent on B's u axis
    across = half_length * sin_d + half_width * cos_d  # A's extent on B's w axis
    if (half_length_b, half_width_b) == (half_length, half_width):
        along_b, across_b = along, across
    else:
        along_b = half_length_b * cos_d + half_width_b * sin_d  # B's extent on A's u axis
        across_b = half_length_b * sin_d + half_width_b * cos_d  # B's extent on A's w axis
    rel = displacement_a - displacement_b
    center = position_a - position_b

    def dot(p, n):
        return p[..., 0] * n[..., 0] + p[..., 1] * n[..., 1]

    # (unit axis, half extent of A, half extent of B) of the 4 axis directions.
    directions = [(ua, half_length, along_b), (wa, half_width, across_b),
                  (ub, along, half_length_b), (wb, across, half_width_b)]  # fmt: skip
    projected = [(dot(position_a, n), ea, dot(position_b, n), eb, dot(rel, n), dot(center, n), n)
                 for n, ea, eb in directions]  # fmt: skip
    # Highway-env's axis order: -u, w, u, -w of A, then of B.
    signed = [(0, -1), (1, 1), (0, 1), (1, -1), (2, -1), (3, 1), (2, 1), (3, -1)]
    intersecting = will_intersect = None
    best_distance = best_axis = None
    for k, sign in signed:
        pa, ea, pb, eb, vp, toward, n = projected[k]
        pa, pb, vp, toward, n = sign * pa, sign * pb, sign * vp, sign * toward, sign * n
        min_a, max_a, min_b, max_b = pa - ea, pa + ea, pb - eb, pb + eb
        separated = _interval_distance(min_a, max_a, min_b, max_b) > 0
        min_a = jnp.where(vp < 0, min_a + vp, min_a)
        max_a = jnp.where(vp < 0, max_a, max_a + vp)
        distance = _interval_distance(min_a, max_a, min_b, max_b)
        axis = jnp.where((toward > 0)[..., None], n, -n)
        distance_abs = jnp.abs(distance)
        if intersecting is None:
            intersecting, will_intersect = ~separated, ~(distance > 0)
            best_distance, best_axis = distance_abs, axis
        else:
            intersecting = intersecting & ~separated
            will_intersect = will_intersect & ~(distance > 0)
            better = distance_abs < best_distance
            best_distance = jnp.where(better, distance_abs, best_distance)
            best_axis = jnp.where(better[..., None], axis, best_axis)
    translation = jnp.where(will_intersect[..., None], best_distance[..., None] * best_axis, 0.0)
    return intersecting, will_intersect, translation
