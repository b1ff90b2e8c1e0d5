"""Lane lines of road networks in a frame, drawn as highway-env draws them: each stripe
or continuous piece a straight segment between `lane.position(s, +-w/2)` end points,
traced with pygame-ce's own line algorithm (its draw.c) and scattered into the frame.
Port of highway_env/road/graphics.py::LaneGraphics (highway-env 1.12.1).

`render.Camera` gives the frame (size, scaling, centering, line width, stripe count).
"""

import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxhighway.lanes import LaneTable, local_coordinates, position_at
from jaxhighway.network import CONTINUOUS, CONTINUOUS_LINE, STRIPED

# road/graphics.py::LaneGraphics
STRIPE_SPACING = 4.33  # [m]
STRIPE_LENGTH = 3.0  # [m]

PIXEL_LIMIT = 16383  # [px] |line end points| are clipped to this (int32-exact Bresenham)
SEGMENT_STRETCH = 1.5  # bound on a segment's pixel length / (its length in s * scaling)


def _bresenham(p1: Array, p2: Array) -> tuple[Array, ...]:
    """Per line from pixel p1 to pixel p2 ((..., 2) int32): x-major (|dx| > |dy|), the
    major and minor lengths D >= d, the major and minor steps (+-1), and the start's major
    and minor coordinates."""
    x1, y1, x2, y2 = p1[..., 0], p1[..., 1], p2[..., 0], p2[..., 1]
    dx, dy = jnp.abs(x2 - x1), jnp.abs(y2 - y1)
    x_major = dx > dy
    step_x, step_y = jnp.where(x2 > x1, 1, -1), jnp.where(y2 > y1, 1, -1)
    return (
        x_major,
        jnp.where(x_major, dx, dy),
        jnp.where(x_major, dy, dx),
        jnp.where(x_major, step_x, step_y),
        jnp.where(x_major, step_y, step_x),
        jnp.where(x_major, x1, y1),
        jnp.where(x_major, y1, x1),
    )


def _line_index(p1: Array, p2: Array, drawn: Array, j: Array, width: int, camera: Any) -> Array:
    """Flat frame index (height * width: dropped) of the pixels of pygame's `draw.line`
    from pixel p1 to pixel p2 ((..., 2) int32) of `width` px at major offsets j ((..., J)
    int32, from p1 along the line): shape (..., J, width).

    Bresenham's points (pygame-ce src_c/draw.c::draw_line, draw_line_width): at major
    offset j in [0, D], the minor offset along the travel direction is ceil(j d / D - 1/2),
    the integer m with (2m - 1) D < 2 j d <= (2m + 1) D; a thick line covers minor offsets
    [-(width - 1) // 2, width // 2] around each point. pygame clips thick lines to the
    frame before tracing them, which this does not; on 3000 random segments of width 1-3
    crossing the frame's edges, and on intersection-v0's 2 px lines, the pixels are the same.
    """
    x_major, big, small, step, step_minor, major0, minor0 = (
        a[..., None] for a in _bresenham(p1, p2)
    )
    big1 = jnp.maximum(big, 1)
    # 2 j d + D < 2^31: |end points| <= PIXEL_LIMIT, so D, d <= 2 PIXEL_LIMIT, and j <= D.
    m = (2 * jnp.clip(j, 0, big) * small + big1 - 1) // (2 * big1)
    major = (major0 + step * j)[..., None]
    t = jnp.arange(-((width - 1) // 2), width // 2 + 1, dtype=jnp.int32)
    minor = (minor0 + step_minor * m)[..., None] + t
    x_major = x_major[..., None]
    x, y = jnp.where(x_major, major, minor), jnp.where(x_major, minor, major)
    w, h = camera.width, camera.height
    valid = (drawn[..., None] & (j >= 0) & (j <= big))[..., None]
    valid &= (x >= 0) & (x < w) & (y >= 0) & (y < h)
    return jnp.where(valid, y * w + x, h * w)


def frame_origin(focus: Array, camera: Any) -> Array:
    """World position [m] of the frame's top-left corner, in highway-env's operation order
    (WorldSurface.move_display_window_to): with x64, pixels int((p - origin) * S) are
    highway-env's own."""
    cx, cy = camera.centering
    w, h, s = camera.width, camera.height, camera.scaling
    return focus - jnp.asarray([cx * w / s, cy * h / s], focus.dtype)


def network_road_layer(
    focus: Array, lanes: LaneTable, camera: Any, line_types: tuple[tuple[int, int], ...]
) -> Array:
    """(height, width) bool mask of the white lane-line pixels of a road network.

    Port of road/graphics.py::LaneGraphics.display for every lane side whose line type
    (`RoadSpec.line_types`, left then right) is drawn: from the lane coordinate s of the
    frame's top-left world point (`lanes.local_coordinates`), stripes_count segments from
    s0 = (int(s) // 4.33 - stripes_count // 2) * 4.33, each clipped to [0, length] and
    skipped when not longer than 1.5 m; STRIPED: [s0 + 4.33 k, + 3 m]; CONTINUOUS:
    [s0 + 4.33 k, + 4.33 m]; CONTINUOUS_LINE: one segment [s0, s0 + 4.33 stripes_count +
    3 m]. Each segment is pygame's straight line between the pixels of its end points
    `lane.position(s, -+width / 2)` (`lanes.position_at`), so the lines of curved lanes are
    chords, as highway-env draws them (a CONTINUOUS_LINE side of a sine lane is one
    straight line).

    The segments are traced point by point (`_line_index`) and scattered into the mask:
    a frame costs O(drawn sides x stripes_count x segment pixels), not O(lanes x pixels).
    STRIPED/CONTINUOUS segments longer than SEGMENT_STRETCH x their length in s (sine
    lanes with slopes over 48 degrees, lines of arcs under 4 m radius) are cut short.
    """
    s = camera.scaling
    w, h = camera.width, camera.height
    origin = frame_origin(focus, camera)
    lw, count = camera.line_width, camera.stripes_count

    def to_px(p):  # WorldSurface.vec2pix
        p = jnp.clip(jnp.trunc((p - origin) * s), -PIXEL_LIMIT, PIXEL_LIMIT)
        return p.astype(jnp.int32)

    def side_lanes(kind):
        """Lane rows (E, 1), lateral offsets (E, 1) and lane ids of the sides of `kind`."""
        group = [(lane, side) for lane, kinds in enumerate(line_types)
                 for side, k in enumerate(kinds) if k == kind]  # fmt: skip
        if not group:
            return None
        ids = np.asarray([lane for lane, _ in group])
        rows_ = jax.tree.map(lambda a: a[:, None], lanes.take(ids))
        side = jnp.asarray([[side - 0.5] for _, side in group], rows_.width.dtype)
        return rows_, side * rows_.width, ids  # lat = (side - 0.5) * lane.width_at(s)

    def ends(rows_, lat, a, b):  # draw_stripes: pixels of the clipped segments' ends
        p1 = to_px(position_at(rows_, a, lat, exact=True))
        p2 = to_px(position_at(rows_, b, lat, exact=True))
        return p1, p2, jnp.abs(a - b) > 0.5 * STRIPE_LENGTH

    # Index of each lane's first stripe: int(s_origin) // 4.33 - stripes_count // 2.
    s_origin, _ = local_coordinates(lanes, origin, exact=True)
    first = jnp.floor(jnp.trunc(s_origin) / STRIPE_SPACING) - count // 2
    index = []
    group = side_lanes(CONTINUOUS_LINE)
    if group is not None:
        rows_, lat, ids = group
        s0 = first[ids][:, None] * STRIPE_SPACING
        a = jnp.clip(s0, 0, rows_.length)
        b = jnp.clip(s0 + count * STRIPE_SPACING + STRIPE_LENGTH, 0, rows_.length)
        p1, p2, drawn = ends(rows_, lat, a, b)
        # One long line per side: trace it over the frame's extent along its major axis.
        _, _, _, step, _, major0, _ = _bresenham(p1, p2)  # (E, 1)
        j = (jnp.arange(max(w, h), dtype=jnp.int32) - major0[..., None]) * step[..., None]
        index.append(_line_index(p1, p2, drawn, j, lw, camera).ravel())
    points = int(math.ceil(SEGMENT_STRETCH * STRIPE_SPACING * s)) + 2
    j = jnp.arange(points, dtype=jnp.int32)
    for kind, length in ((STRIPED, STRIPE_LENGTH), (CONTINUOUS, STRIPE_SPACING)):
        group = side_lanes(kind)
        if group is None:
            continue
        rows_, lat, ids = group
        # s0 + k * 4.33 (E, count), in highway-env's operation order.
        start = first[ids][:, None] * STRIPE_SPACING + jnp.arange(count) * STRIPE_SPACING
        a = jnp.clip(start, 0, rows_.length)
        b = jnp.clip(start + length, 0, rows_.length)
        p1, p2, drawn = ends(rows_, lat, a, b)
        index.append(_line_index(p1, p2, drawn, j, lw, camera).ravel())
    mask = jnp.zeros(h * w, bool)
    if index:
        mask = mask.at[jnp.concatenate(index)].set(True, mode="drop")
    return mask.reshape(h, w)
