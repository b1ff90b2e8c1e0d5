"""Rotated sprites as pygame draws them: the per-pixel classes of a vehicle's or an
obstacle's sprite rotated by its heading and the offset at which highway-env blits it.
Port of highway_env/vehicle/graphics.py::VehicleGraphics.blit_rotate and pygame-ce's
transform.rotate (its 16.16 fixed-point nearest-pixel mapping, exact quarter turns) and
math.Vector2.rotate; `jaxhighway.render` places and paints them.
"""

import functools
import math

import jax.numpy as jnp
from jax import Array

STRAIGHT_HEADING = 2 * math.pi / 180  # [rad] smaller headings are drawn as 0

# A sprite: (side [px] of its square surface, body rect, headlight rects), rects (x, y,
# w, h) [px] as VehicleGraphics.display draws them.
Sprite = tuple[int, tuple[int, int, int, int], tuple[tuple[int, int, int, int], ...]]


def sprite_classes(dx: Array, dy: Array, sprite: Sprite) -> Array:
    """Class of the unrotated sprite's pixel at 16.16 fixed-point source coordinates (dx,
    dy) (column dx >> 16, row dy >> 16), int32: 0 transparent (also outside the sprite),
    1 body, 2 headlight, 3 outline, as drawn in that order (the filled body, the
    headlights, then a 1 px outline of the body). Compared in fixed point (u >= x is
    dx >= x 2^16): no shifts and no table lookup (gathers are slow on XLA:CPU)."""
    _, body, lights = sprite
    one = 65536

    def inside(rect):
        x, y, w, h = rect
        return (dx >= x * one) & (dx < (x + w) * one) & (dy >= y * one) & (dy < (y + h) * one)

    bx, by, bw, bh = body
    in_body = inside(body)
    interior = inside((bx + 1, by + 1, bw - 2, bh - 2))
    classes = jnp.where(in_body, 1, 0)
    for light in lights:
        classes = jnp.where(inside(light), 2, classes)
    return jnp.where(in_body & ~interior, 3, classes).astype(jnp.int32)


def rotated_sprites(heading: Array, sprite: Sprite) -> tuple[Array, Array]:
    """Sprites rotated and placed as highway-env's `blit_rotate` does with pygame.

    The image of each object is rotated by np.rad2deg(-h) degrees (h = heading, 0 within
    2 degrees of straight) with pygame's `transform.rotate` (its angle parsed as a C
    float; nearest-pixel inverse mapping in 16.16 fixed point onto an int(L (|cos| +
    |sin|)) px square), and its top-left corner lands at the object's pixel plus the
    offset `blit_rotate` computes from the rotated bounding box and pivot (pygame's
    Vector2.rotate, in the float dtype), truncated towards zero as pygame's blit does.

    Args:
        heading: (N,) [rad].
        sprite: the unrotated sprite (side L, rects), static (`sprite_classes`).

    Returns:
        (classes (N, P, P) int32 of the rotated image's pixels (rows, columns; 0 outside
        it), corner (N, 2) [px] offset (x, y) of its top-left corner from the object's
        pixel, before the truncation), with P = int(L sqrt 2) + 1.

    Source: highway_env/vehicle/graphics.py::VehicleGraphics.blit_rotate; pygame-ce's
    transform.rotate and math.Vector2.rotate.
    """
    f = heading.dtype
    side = sprite[0]
    patch = int(side * math.sqrt(2)) + 1
    h = jnp.where(jnp.abs(heading) > STRAIGHT_HEADING, heading, 0.0)
    angle = -h * (180 / math.pi)  # np.rad2deg
    # transform.rotate: the angle as a C float; multiples of 90 degrees are exact turns,
    # others an inverse mapping with the sine and cosine in double.
    angle32 = angle.astype(jnp.float32).astype(f)
    quarter = jnp.fmod(angle32, 90.0) == 0
    rad = angle32 * 0.01745329251994329
    sin, cos = jnp.sin(rad), jnp.cos(rad)
    cx, sy = cos * side, sin * side
    size = jnp.max(jnp.abs(jnp.stack([cx + sy, cx - sy, -cx + sy, -cx - sy])), axis=0)
    n = jnp.where(quarter, side, jnp.trunc(size).astype(jnp.int32))  # width = height [px]

    def fixed(x):  # C's (int) of a double
        return jnp.trunc(x).astype(jnp.int32)

    isin, icos = fixed(sin * 65536), fixed(cos * 65536)
    offset = (side - n) * 32768
    ax = n * 32768 - fixed(cos * ((n - 1) * 32768).astype(f))
    ay = n * 32768 - fixed(sin * ((n - 1) * 32768).astype(f))
    i = jnp.arange(patch, dtype=jnp.int32)[None, None, :]  # columns x
    j = jnp.arange(patch, dtype=jnp.int32)[None, :, None]  # rows y

    def per_object(a):
        return a[:, None, None]

    centre = per_object(n // 2) - j
    dx = per_object(ax) + per_object(isin) * centre + per_object(offset) + per_object(icos) * i
    dy = per_object(ay) - per_object(icos) * centre + per_object(offset) + per_object(isin) * i
    inside = (i < per_object(n)) & (j < per_object(n))
    # rotate90: (angle / 90) % 4 counter-clockwise turns (C's division and remainder),
    # as the centres of the source pixels they copy.
    q = jnp.trunc(angle32 / 90).astype(jnp.int32)
    turns = per_object(jnp.remainder(q, 4))  # C's negative remainders + 4
    last = side - 1
    u90 = jnp.select([turns == 1, turns == 2, turns == 3], [last - j, last - i, j], i)
    v90 = jnp.select([turns == 1, turns == 2, turns == 3], [i, last - j, last - i], j)
    quarter3 = per_object(quarter)
    dx = jnp.where(quarter3, u90 * 65536 + 32768, dx)
    dy = jnp.where(quarter3, v90 * 65536 + 32768, dy)
    classes = jnp.where(inside, sprite_classes(dx, dy, sprite), 0)
    # blit_rotate's corner: Vector2.rotate(angle) of the box corners and of the pivot
    # (in radians in [0, 2 pi), exact quarter turns within its epsilon 1e-6).
    a = jnp.fmod(angle * (math.pi / 180), 2 * math.pi)
    a = jnp.where(a < 0, a + 2 * math.pi, a)
    eps = 1e-6
    exact = jnp.fmod(a + eps, math.pi / 2) < 2 * eps
    k = jnp.trunc((a + eps) / (math.pi / 2)).astype(jnp.int32) % 4
    s2 = jnp.where(exact, jnp.select([k == 1, k == 3], [1.0, -1.0], 0.0), jnp.sin(a))
    c2 = jnp.where(exact, jnp.select([k == 0, k == 2], [1.0, -1.0], 0.0), jnp.cos(a))
    half = side / 2

    def rotate(x, y):
        return c2 * x - s2 * y, s2 * x + c2 * y

    corners = [rotate(x, y) for x, y in ((0.0, 0.0), (side, 0.0), (side, -side), (0.0, -side))]
    min_x = functools.reduce(jnp.minimum, [x for x, _ in corners])
    max_y = functools.reduce(jnp.maximum, [y for _, y in corners])
    pivot_x, pivot_y = rotate(half, -half)
    move_x, move_y = pivot_x - half, pivot_y + half
    return classes, jnp.stack([min_x - move_x, move_y - max_y], axis=-1)
