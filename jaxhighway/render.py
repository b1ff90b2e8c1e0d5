"""Top-down RGB frames in highway-env's look, as a pure JAX function (jit/vmap/scan).

Port of highway_env/envs/common/graphics.py::EnvViewer.display, road/graphics.py::
WorldSurface, LaneGraphics, RoadGraphics, RoadObjectGraphics and vehicle/graphics.py::
VehicleGraphics (highway-env 1.12.1), for the straight highway road (`HighwayEnv`) and for
road networks (`NetworkEnv`: merge-v0, ...; straight, sine and circular lanes, obstacles).

- Camera (`WorldSurface`): the focus is the chosen controlled vehicle; origin = focus -
  (cx * W / S, cy * H / S) with `centering` (cx, cy) and `scaling` S [px/m]; a world point
  (x, y) lands on pixel column int((x - ox) * S), row int((y - oy) * S) (no y flip).
- Road: grey background (100, 100, 100); white lane lines max(int(0.3 S), 1) px wide:
  continuous on both road edges, striped (3 m stripes every 4.33 m, phase-locked to x = 0)
  between lanes; nothing outside x in [0, 10000] m.
- Vehicles: highway-env's sprite (a square of int(7 S) px holding a 5 m x 2 m body, two
  headlights in the lightened colour and a 1 px (60, 60, 60) outline), rotated by the
  heading (headings under 2 degrees drawn straight) as pygame's `transform.rotate` does
  (its fixed-point nearest-pixel mapping, exact quarter turns) and placed as
  `blit_rotate` places it, painted in `road.vehicles` order (later slots on top).
  Colours: crashed RED (255, 100, 100), controlled (MDP) vehicles GREEN (50, 200, 0),
  traffic (IDM) BLUE (100, 200, 255).

Road networks (`render(state, env, params=params)`: the lane table and the obstacles live
in the params; `network_road_layer`, `_render_network`):
- Lane lines: every lane side with a drawn line type, as LaneGraphics.display draws it:
  segments of the lane (3 m stripes every 4.33 m phase-locked to s = 0, or 4.33 m pieces
  of a continuous curve, or one long CONTINUOUS_LINE segment) inside highway-env's stripe
  window around the frame, clipped to the lane, each one pygame's straight 1 px (or
  max(int(0.3 S), 1) px) Bresenham line between the pixels of its end points, so curved
  lanes are drawn as chords and a sine lane's CONTINUOUS_LINE sides as straight lines,
  as in highway-env. The segments are traced and scattered (no per-pixel lane search).
- Obstacles (road.objects), before the vehicles: a YELLOW (200, 200, 0) square of
  int(2 S) px with the same 1 px outline, rotated like the vehicles. (highway-env turns
  a hit obstacle RED; the state does not record obstacle hits, so they stay yellow.)
- Pixels are int((p - origin) * S) with highway-env's origin = focus - (cx W, cy H) / S,
  so with x64 the frames are highway-env's pixel for pixel (straight vehicles); in
  float32 a line end or the ego can land one pixel over where highway-env's float64
  value sits within rounding of a pixel boundary.

With x64 the frames are highway-env's pixel for pixel, turning vehicles included
(tests/test_render.py, tests/test_grayscale.py). Trajectories, the agent display callback
and observation overlays are not drawn.

Cost: the highway's lane lines are separable (row mask x column mask); each vehicle's
sprite is evaluated on a fixed-size patch (int(L sqrt 2) + 1 = 54 px square at S = 5.5)
and the patches are merged with one scatter-max (later slots win), so a frame costs about
H * W + N * patch^2 operations and no sequential loop (about 2 ms per 600 x 150 frame of
highway-v0 on a 2-core CPU, see bench/results/render.md). A road network's lines cost
O(drawn sides x stripes per side x pixels per stripe) scattered points (under 1 ms per
merge-v0 frame).
"""

import functools
import numbers
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxhighway.camera import OBSTACLE_LENGTH, TIRE_LENGTH, Camera, make_camera
from jaxhighway.constants import LANE_LENGTH, LENGTH
from jaxhighway.lanes import LaneTable
from jaxhighway.network import RoadSpec
from jaxhighway.road_lines import STRIPE_LENGTH, STRIPE_SPACING, frame_origin, network_road_layer
from jaxhighway.sprites import Sprite, rotated_sprites

# Colours (road/graphics.py::WorldSurface, vehicle/graphics.py::VehicleGraphics)
GREY = (100, 100, 100)
WHITE = (255, 255, 255)
RED = (255, 100, 100)
GREEN = (50, 200, 0)
BLUE = (100, 200, 255)
OUTLINE = (60, 60, 60)  # VehicleGraphics.BLACK
YELLOW = (200, 200, 0)  # RoadObjectGraphics.YELLOW: obstacles
EGO_COLOR = GREEN
TRAFFIC_COLOR = BLUE
CRASHED_COLOR = RED

OBSTACLE_KIND = 3  # colour kind after crashed / controlled / traffic vehicles


def lighten(color: tuple[int, ...], ratio: float = 0.68) -> tuple[int, ...]:
    """Source: vehicle/graphics.py::VehicleGraphics.lighten"""
    return tuple(min(int(c / ratio), 255) for c in color)


def render(
    state: Any,
    env: Any,
    *,
    params: Any = None,
    agent: int | Array = 0,
    width: int | None = None,
    height: int | None = None,
    scaling: float | None = None,
    centering: tuple[float, float] | None = None,
) -> Array:
    """Top-down RGB frame of one state, in highway-env's look.

    Pure and traceable: jit it, vmap it over envs (batched states) or scan it over time.
    Called outside jit, it runs a cached compiled kernel.

    Args:
        state: an unbatched `EnvState` (or its `Vehicles`).
        env: the `HighwayEnv` (or its `EnvConfig`), or a road-network `NetworkEnv`
            (merge-v0, ...): lane count or road's line types, controlled slots, and the
            defaults of the size arguments.
        params: the env's params; required for a `NetworkEnv` (its lane table and
            obstacles, unbatched: vmap over batched ones), unused for the straight
            highway.
        agent: index of the controlled vehicle the camera follows (0..num_agents-1); a
            Python int, or an int array (traced, clipped to the valid range).
        width, height: frame size [px], Python ints (default: config "screen_width",
            "screen_height", i.e. 600 x 150).
        scaling: [px/m], a Python float (default: config "scaling", 5.5).
        centering: (cx, cy) focus position as fractions of the frame (default: config
            "centering_position", (0.3, 0.5)).

    Returns:
        uint8 (height, width, 3).

    Raises:
        ValueError: a size argument that is not a static Python number or out of range,
            `agent` out of range, a batched state (vmap over it instead), or a
            `NetworkEnv` without its `params`.
    """
    camera = make_camera(env, width, height, scaling, centering)
    vehicles = getattr(state, "vehicles", state)
    num_agents = len(camera.controlled)
    if isinstance(agent, bool):
        raise ValueError(f"agent must be an int, got {agent!r}")
    if isinstance(agent, numbers.Integral):
        if not 0 <= agent < num_agents:
            raise ValueError(f"agent={agent} is out of range: the env has {num_agents} "
                             "controlled vehicle(s)")  # fmt: skip
    elif jnp.shape(agent) != () or not jnp.issubdtype(jnp.result_type(agent), jnp.integer):
        raise ValueError(f"agent must be an int scalar, got {agent!r}")
    position = vehicles.position
    if jnp.ndim(position) != 2 or jnp.shape(position)[-1] != 2:
        raise ValueError(
            f"state.vehicles.position has shape {jnp.shape(position)}; render draws one "
            "state (num_vehicles, 2): jax.vmap it over batched states"
        )
    spec = getattr(env, "spec", None)
    if isinstance(spec, RoadSpec):
        lanes, obstacles = _network_road(params, spec)
        present = vehicles.present
        if present is None:
            present = jnp.ones(jnp.shape(position)[0], bool)
        return _render_network(
            position, vehicles.heading, vehicles.crashed, vehicles.is_controlled, present,
            jnp.asarray(agent, jnp.int32), lanes, obstacles.position, obstacles.heading,
            camera, spec.line_types,
        )  # fmt: skip
    return _render(
        position, vehicles.heading, vehicles.crashed, vehicles.is_controlled,
        jnp.asarray(agent, jnp.int32), camera,
    )  # fmt: skip


def _network_road(params: Any, spec: RoadSpec) -> tuple[LaneTable, Any]:
    """The lane table and obstacles of a network env's params, checked."""
    if params is None:
        raise ValueError(
            "render needs params= for a road-network env (NetworkEnv): its lane table and "
            "obstacles live in the params, e.g. jaxhighway.render(state, env, params=params)"
        )
    lanes, obstacles = getattr(params, "lanes", None), getattr(params, "obstacles", None)
    if not isinstance(lanes, LaneTable) or obstacles is None:
        raise ValueError(f"params must be the env's NetworkParams (with .lanes and .obstacles), "
                         f"got {type(params).__name__}")  # fmt: skip
    if jnp.shape(lanes.kind) != (spec.num_lanes,):
        raise ValueError(
            f"params.lanes has kind shape {jnp.shape(lanes.kind)}, expected ({spec.num_lanes},) "
            "for this env's road: render draws one road (vmap over batched params)"
        )
    if jnp.ndim(obstacles.position) != 2 or jnp.shape(obstacles.position)[-1] != 2:
        raise ValueError(f"params.obstacles.position has shape {jnp.shape(obstacles.position)}, "
                         "expected (num_obstacles, 2) (vmap over batched params)")  # fmt: skip
    return lanes, obstacles


def _to_pixel(value: Array, focus: Array, offset: float, scaling: float) -> Array:
    """int((value - origin) * S) with origin = focus - offset / S, computed relative to the
    focus (float32-safe far down the road; the focus lands exactly on pixel `offset`)."""
    return jnp.trunc((value - focus) * scaling + offset).astype(jnp.int32)


def _focus(position: Array, agent: Array, camera: Camera) -> Array:
    """Position [m] of the controlled vehicle `agent` (clipped to the valid range)."""
    controlled = jnp.asarray(camera.controlled, jnp.int32)
    return position[controlled[jnp.clip(agent, 0, len(camera.controlled) - 1)]]


def road_layer(focus: Array, camera: Camera) -> Array:
    """(height, width) bool mask of the white lane-line pixels for a camera focus [m]."""
    s = camera.scaling
    off_x, off_y = camera.centering[0] * camera.width, camera.centering[1] * camera.height
    rows = jnp.arange(camera.height)
    cols = jnp.arange(camera.width)

    def to_col(x):
        return _to_pixel(x, focus[0], off_x, s)

    # Continuous lines: one segment over the lane, clipped to [0, LANE_LENGTH].
    solid_cols = (cols >= to_col(0.0)) & (cols <= to_col(LANE_LENGTH))
    # Striped lines: stripes [4.33 m, 4.33 m + 3] (both end pixels drawn), clipped to the
    # lane and skipped when shorter than half a stripe; test the stripes around each column.
    x = focus[0] + (cols + 0.5 - off_x) / s
    m0 = jnp.floor(x / STRIPE_SPACING)
    striped_cols = jnp.zeros(camera.width, bool)
    for dm in (-1, 0, 1):
        start = (m0 + dm) * STRIPE_SPACING
        end = jnp.clip(start + STRIPE_LENGTH, 0.0, LANE_LENGTH)
        start = jnp.clip(start, 0.0, LANE_LENGTH)
        drawn = jnp.abs(end - start) > 0.5 * STRIPE_LENGTH
        striped_cols |= drawn & (cols >= to_col(start)) & (cols <= to_col(end))
    mask = jnp.zeros((camera.height, camera.width), bool)
    w = camera.line_width
    for y, striped in camera.lines:
        # pygame draws a w px line on rows [row - (w - 1) // 2, +w).
        row = _to_pixel(jnp.asarray(y, focus.dtype), focus[1], off_y, s) - (w - 1) // 2
        row_mask = (rows >= row) & (rows < row + w)
        mask |= row_mask[:, None] & (striped_cols if striped else solid_cols)[None, :]
    return mask


def vehicle_sprite(camera: Camera) -> Sprite:
    """The vehicles' sprite at the camera's scaling."""
    rects = camera.sprite
    side = camera.pix(LENGTH + 2 * TIRE_LENGTH)
    return side, rects["body"], (rects["light_left"], rects["light_right"])


def obstacle_sprite(camera: Camera) -> Sprite:
    """The obstacles' sprite (RoadObjectGraphics.display): a body and its outline."""
    return camera.pix(OBSTACLE_LENGTH), camera.obstacle_sprite, ()


def _sprite_pixels(
    position: Array,
    focus: Array,
    heading: Array,
    sprite: Sprite,
    camera: Camera,
    origin: Array | None = None,
) -> tuple[Array, Array]:
    """(classes, flat frame index) (N, P, P) of each pixel of the rotated sprites
    (`rotated_sprites`) of objects at `position`; the index is height * width (dropped)
    off the frame and where the class is 0. The objects' pixels are computed relative to
    the focus, or, given the frame's `origin`, as highway-env computes them,
    int((position - origin) * S)."""
    s = camera.scaling
    w, h = camera.width, camera.height
    cx, cy = camera.centering
    if origin is None:
        rel = jnp.clip(position - focus, -1e5, 1e5)  # keeps pixel indices in int32
        px = _to_pixel(rel[:, 0], 0.0, cx * w, s)
        py = _to_pixel(rel[:, 1], 0.0, cy * h, s)
    else:
        rel = jnp.clip(position - origin, -1e5, 1e5)
        px = _to_pixel(rel[:, 0], 0.0, 0.0, s)
        py = _to_pixel(rel[:, 1], 0.0, 0.0, s)
    cls, corner = rotated_sprites(heading, sprite)
    half = sprite[0] / 2
    # blit_rotate: pos - origin_pos + corner, left to right; blit truncates towards zero.
    left = jnp.trunc(px.astype(corner.dtype) - half + corner[:, 0]).astype(jnp.int32)
    top = jnp.trunc(py.astype(corner.dtype) - half + corner[:, 1]).astype(jnp.int32)
    offsets = jnp.arange(cls.shape[-1], dtype=jnp.int32)
    rows = top[:, None, None] + offsets[None, :, None]
    cols = left[:, None, None] + offsets[None, None, :]
    inside = (cls > 0) & (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    return cls, jnp.where(inside, rows * w + cols, h * w)  # h * w: dropped


@functools.partial(jax.jit, static_argnames=("camera",))
def _render(
    position: Array,
    heading: Array,
    crashed: Array,
    is_controlled: Array,
    agent: Array,
    camera: Camera,
) -> Array:
    w, h = camera.width, camera.height
    focus = _focus(position, agent, camera)

    # Road: grey, white lane lines.
    lines = road_layer(focus, camera)

    # Vehicles: each one's sprite classes on a fixed-size patch around its pixel. Painter's
    # order (later slots on top) without a sequential loop: one scatter-max of
    # code = slot * 16 + colour kind * 4 + class picks, per pixel, the last slot covering it.
    n = position.shape[0]
    # With x64 the vehicles' pixels are highway-env's int((p - origin) * S); in float32
    # relative to the focus (the ego exactly on its pixel far down the road).
    origin = frame_origin(focus, camera) if position.dtype == jnp.float64 else None
    cls, index = _sprite_pixels(position, focus, heading, vehicle_sprite(camera), camera, origin)
    kind = jnp.where(crashed, 0, jnp.where(is_controlled, 1, 2)).astype(jnp.int32)
    code = (jnp.arange(n, dtype=jnp.int32) * 16 + kind * 4)[:, None, None] + cls
    winner = jnp.full(h * w, -1, jnp.int32).at[index.ravel()].max(code.ravel(), mode="drop")
    # Colour id per pixel: 0 road, 1 lane line, 2 + kind * 4 + class for vehicles; then one
    # lookup in a constant table. (Materialised first: fused into the RGB lookup, the
    # road mask would be recomputed per channel, several times slower on CPU.)
    ids = jnp.where(winner.reshape(h, w) >= 0, 2 + winner.reshape(h, w) % 16, lines)
    ids = jax.lax.optimization_barrier(ids)
    return jnp.asarray(color_table())[ids]


@functools.partial(jax.jit, static_argnames=("camera", "line_types"))
def _render_network(
    position: Array,
    heading: Array,
    crashed: Array,
    is_controlled: Array,
    present: Array,
    agent: Array,
    lanes: LaneTable,
    obstacle_position: Array,
    obstacle_heading: Array,
    camera: Camera,
    line_types: tuple[tuple[int, int], ...],
) -> Array:
    w, h = camera.width, camera.height
    focus = _focus(position, agent, camera)
    origin = frame_origin(focus, camera)
    lines = network_road_layer(focus, lanes, camera, line_types)

    # Obstacles then vehicles (EnvViewer.display), merged as in `_render`: obstacle j gets
    # code j * 16 + OBSTACLE_KIND * 4 + class, vehicle slot i (i + M) * 16 + kind * 4 + class.
    n, m = position.shape[0], obstacle_position.shape[0]
    cls, index = _sprite_pixels(position, focus, heading, vehicle_sprite(camera), camera, origin)
    kind = jnp.where(crashed, 0, jnp.where(is_controlled, 1, 2)).astype(jnp.int32)
    code = ((jnp.arange(n, dtype=jnp.int32) + m) * 16 + kind * 4)[:, None, None] + cls
    index = jnp.where(present[:, None, None], index, h * w)  # absent: dropped below
    index, code = index.ravel(), code.ravel()
    if m:
        o_cls, o_index = _sprite_pixels(
            obstacle_position.astype(position.dtype), focus,
            obstacle_heading.astype(heading.dtype), obstacle_sprite(camera), camera, origin,
        )  # fmt: skip
        o_code = (jnp.arange(m, dtype=jnp.int32) * 16 + OBSTACLE_KIND * 4)[:, None, None] + o_cls
        index = jnp.concatenate([o_index.ravel(), index])
        code = jnp.concatenate([o_code.ravel(), code])
    winner = jnp.full(h * w, -1, jnp.int32).at[index].max(code, mode="drop")
    ids = jnp.where(winner.reshape(h, w) >= 0, 2 + winner.reshape(h, w) % 16, lines)
    ids = jax.lax.optimization_barrier(ids)
    return jnp.asarray(network_color_table())[ids]


@functools.cache
def network_color_table() -> np.ndarray:
    """uint8 (18, 3): `color_table`, then the obstacles' (OBSTACLE_KIND) classes: unused,
    body YELLOW, unused, outline."""
    obstacle = [YELLOW, YELLOW, lighten(YELLOW), OUTLINE]
    return np.concatenate([color_table(), np.asarray(obstacle, np.uint8)])


@functools.cache
def color_table() -> np.ndarray:
    """uint8 (14, 3) RGB of each colour id: road, lane line, then (kind, class) for kinds
    crashed/controlled/traffic and classes 0 (unused), body, headlight, outline."""
    table = [GREY, WHITE]
    for color in (CRASHED_COLOR, EGO_COLOR, TRAFFIC_COLOR):
        table += [color, color, lighten(color), OUTLINE]
    return np.asarray(table, np.uint8)
