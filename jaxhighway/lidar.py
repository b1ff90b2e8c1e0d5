"""LidarObservation on any road. Port of
highway_env/envs/common/observation.py::LidarObservation (highway-env 1.12.1), with
utils.rect_corners and utils.distance_to_rect.

`cells` rays leave the observer's centre at angles k 2 pi / cells (k = 0 east, world
axes); each sector [k - 1/2, k + 1/2) x 2 pi / cells holds [distance, relative speed
along the ray] of the nearest vehicle in it, initialised to [maximum_range,
maximum_range] (the speed column too, as highway-env). Each vehicle within
`maximum_range` of the observer (centre distance) first claims its centre's sector at
its centre distance minus half its width, then every sector its corners span at the
distance where that sector's ray enters its 5 x 2 m rectangle; then the static obstacles
(`road.objects`, 2 x 2 m, speed 0) the same way. highway-env stores the grid in float32
and compares each new float64 distance with the stored float32 one, object by object in
`road.vehicles + road.objects` order: the port scans them in that order with the same
float32 grid. With `normalize`, the grid is divided by maximum_range.
"""

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxhighway.constants import LENGTH, OBSTACLE_SIZE, WIDTH
from jaxhighway.kinematics import heading_direction
from jaxhighway.numerics import dot2, elementwise, matmul2
from jaxhighway.types import Vehicles
from jaxhighway.utils import divide


def rect_corners(length: float, width: float) -> tuple[tuple[float, float], ...]:
    """utils.rect_corners' corners of a length x width rectangle in its own frame, in
    order."""
    return ((-length / 2, -width / 2), (-length / 2, width / 2), (length / 2, width / 2),
            (length / 2, -width / 2))  # fmt: skip


CORNERS = rect_corners(LENGTH, WIDTH)


def _arctan2(y: Array, x: Array, exact: bool) -> Array:
    return elementwise(lambda xp, y, x: xp.arctan2(y, x), y, x, exact=exact)


def _sector(angle: Array, width: float, cells: int) -> Array:
    """`angle_to_index`: int(floor(angle / width)) % cells (Python's non-negative mod)."""
    return jnp.floor(divide(angle, width)).astype(jnp.int32) % cells


def _interval_distance(min_a, max_a, min_b, max_b):
    """utils.interval_distance (negative where the intervals overlap)."""
    return jnp.where(min_a < min_b, min_b - max_a, min_a - max_b)


def ray_distances(origin: Array, qr: Array, qr_norm: Array, corners: Array, exact: bool) -> Array:
    """utils.distance_to_rect of every ray [origin, origin + qr] with one rectangle:
    (cells,) [m], inf where the ray misses it.

    Args:
        origin: (2,) [m] the rays' start R.
        qr: (cells, 2) Q - R as highway-env rounds it; qr_norm: (cells,) |Q - R|.
        corners: (4, 2) [m] the rectangle's corners A, B, C, D.
    """
    a, b, d = corners[0], corners[1], corners[3]
    u, v = b - a, d - a
    u = divide(u, jnp.sqrt(dot2(u[0], u[1], u[0], u[1], exact)))
    v = divide(v, jnp.sqrt(dot2(v[0], v[1], v[0], v[1], exact)))
    rqu = dot2(qr[:, 0], qr[:, 1], u[0], u[1], exact)
    rqv = dot2(qr[:, 0], qr[:, 1], v[0], v[1], exact)
    ar, br, dr = a - origin, b - origin, d - origin
    i1 = (dot2(ar[0], ar[1], u[0], u[1], exact) / rqu, dot2(br[0], br[1], u[0], u[1], exact) / rqu)
    i2 = (dot2(ar[0], ar[1], v[0], v[1], exact) / rqv, dot2(dr[0], dr[1], v[0], v[1], exact) / rqv)
    # Reversed where the ray runs against the edge (`if rqu >= 0`: NaN reverses too).
    i1 = (jnp.where(rqu >= 0, i1[0], i1[1]), jnp.where(rqu >= 0, i1[1], i1[0]))
    i2 = (jnp.where(rqv >= 0, i2[0], i2[1]), jnp.where(rqv >= 0, i2[1], i2[0]))
    hit = (
        (_interval_distance(i1[0], i1[1], i2[0], i2[1]) <= 0)
        & (_interval_distance(0.0, 1.0, i1[0], i1[1]) <= 0)
        & (_interval_distance(0.0, 1.0, i2[0], i2[1]) <= 0)
    )
    entry = jnp.where(i2[0] > i1[0], i2[0], i1[0])  # Python's max(i1[0], i2[0])
    return jnp.where(hit, entry * qr_norm, jnp.inf)


@jax.named_scope("lidar.observe_lidar")
def observe_lidar(
    vehicles: Vehicles,
    observer: Array,
    cells: int,
    maximum_range: float,
    normalize: bool,
    exact: bool = False,
    obstacles=None,
) -> Array:
    """LidarObservation of one observer, (cells, 2) float32: [distance, relative speed
    along the ray] per sector, divided by maximum_range with `normalize`.

    Args:
        vehicles: the state (every present vehicle but the observer is an obstacle).
        observer: () int slot of the observing vehicle.
        cells: sectors; maximum_range: [m].
        normalize: divide by maximum_range.
        exact: NumPy's rounding of arctan2, the dot products and the corner rotation.
        obstacles: the road's static obstacles (`network_neighbours.Obstacles`), or None.

    Source: highway_env/envs/common/observation.py::LidarObservation.trace
    """
    v = vehicles
    f = v.speed.dtype
    width = 2 * np.pi / cells  # self.angle
    direction = heading_direction(v.heading, exact)
    velocity = v.speed[:, None] * direction
    origin, origin_velocity = v.position[observer], velocity[observer]
    present = jnp.ones(v.speed.shape[0], bool) if v.present is None else v.present
    position = v.position
    local = jnp.broadcast_to(jnp.asarray(CORNERS, f), (v.speed.shape[0], 4, 2))
    if obstacles is not None and obstacles.position.shape[0]:
        m = obstacles.position.shape[0]
        position = jnp.concatenate([position, obstacles.position.astype(f)])
        direction = jnp.concatenate([direction, heading_direction(obstacles.heading.astype(f),
                                                                  exact)])  # fmt: skip
        velocity = jnp.concatenate([velocity, jnp.zeros((m, 2), f)])
        present = jnp.concatenate([present, jnp.ones(m, bool)])
        square = jnp.asarray(rect_corners(OBSTACLE_SIZE, OBSTACLE_SIZE), f)
        local = jnp.concatenate([local, jnp.broadcast_to(square, (m, 4, 2))])
    n = position.shape[0]
    ray_angle = jnp.arange(cells, dtype=f) * width  # index * self.angle
    rays = jnp.stack([jnp.cos(ray_angle), jnp.sin(ray_angle)], axis=-1)  # (cells, 2)
    # Q - R = (origin + range * direction) - origin, as NumPy rounds it (no fused add).
    qr = (origin + jax.lax.optimization_barrier(maximum_range * rays)) - origin
    qr_norm = jnp.sqrt(dot2(qr[:, 0], qr[:, 1], qr[:, 0], qr[:, 1], exact))
    sectors = jnp.arange(cells)

    def obstacle(grid, j):
        d = position[j] - origin
        centre_distance = jnp.sqrt(dot2(d[0], d[1], d[0], d[1], exact))
        seen = (j != observer) & present[j] & ~(centre_distance > maximum_range)
        relative = velocity[j] - origin_velocity
        speeds = dot2(relative[0], relative[1], rays[:, 0], rays[:, 1], exact)  # (cells,)
        # The centre's sector, at the centre distance minus half the width (2 m for
        # vehicles and obstacles alike).
        centre = _sector(_arctan2(d[1], d[0], exact) + width / 2, width, cells)
        distance = centre_distance - WIDTH / 2
        claim = seen & (sectors == centre) & (distance <= grid[:, 0].astype(f))
        grid = jnp.where(claim[:, None], jnp.stack([jnp.full(cells, distance), speeds], -1)
                         .astype(jnp.float32), grid)  # fmt: skip
        # The sectors its corners span (utils.rect_corners: R(heading) @ corners + centre).
        c, s = direction[j, 0], direction[j, 1]
        cx = matmul2(c, -s, local[j, :, 0], local[j, :, 1], exact) + position[j, 0]
        cy = matmul2(s, c, local[j, :, 0], local[j, :, 1], exact) + position[j, 1]
        corners = jnp.stack([cx, cy], -1)
        angles = _arctan2(cy - origin[1], cx - origin[0], exact) + width / 2
        low, high = jnp.min(angles), jnp.max(angles)
        wraps = (low < -np.pi / 2) & (high > np.pi / 2)  # corners either side of +-pi
        low, high = jnp.where(wraps, high, low), jnp.where(wraps, low + 2 * np.pi, high)
        start, end = _sector(low, width, cells), _sector(high, width, cells)
        # start == end takes the wrapped branch: every sector (the misses read inf).
        spanned = jnp.where(start < end, (sectors >= start) & (sectors <= end),
                            (sectors >= start) | (sectors <= end))  # fmt: skip
        distances = ray_distances(origin, qr, qr_norm, corners, exact)
        hit = seen & spanned & (distances <= grid[:, 0].astype(f))
        grid = jnp.where(hit[:, None], jnp.stack([distances, speeds], -1).astype(jnp.float32),
                         grid)  # fmt: skip
        return grid, None

    grid = jnp.full((cells, 2), maximum_range, jnp.float32)
    grid, _ = jax.lax.scan(obstacle, grid, jnp.arange(n))
    if normalize:  # float32 /= maximum_range (a weak Python float: float32 division)
        grid = divide(grid, float(maximum_range))
    return grid
