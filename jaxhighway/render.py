"""Top-down RGB frames in highway-env's look, as a pure JAX function (jit/vmap/scan).

Port of highway_env/envs/common/graphics.py::EnvViewer.display, road/graphics.py::
WorldSurface, LaneGraphics, RoadGraphics and vehicle/graphics.py::VehicleGraphics
(highway-env 1.12.1), for the straight highway road.

- Camera (`WorldSurface`): the focus is the chosen controlled vehicle; origin = focus -
  (cx * W / S, cy * H / S) with `centering` (cx, cy) and `scaling` S [px/m]; a world point
  (x, y) lands on pixel column int((x - ox) * S), row int((y - oy) * S) (no y flip).
- Road: grey background (100, 100, 100); white lane lines max(int(0.3 S), 1) px wide:
  continuous on both road edges, striped (3 m stripes every 4.33 m, phase-locked to x = 0)
  between lanes; nothing outside x in [0, 10000] m.
- Vehicles: highway-env's sprite (a square of int(7 S) px holding a 5 m x 2 m body, two
  headlights in the lightened colour and a 1 px (60, 60, 60) outline), rotated by the
  heading (headings under 2 degrees drawn straight) and centred on the vehicle's pixel,
  painted in `road.vehicles` order (later slots on top). Colours: crashed RED
  (255, 100, 100), controlled (MDP) vehicles GREEN (50, 200, 0), traffic (IDM) BLUE
  (100, 200, 255).

Differences from highway-env: rotated sprites are sampled per pixel (pygame rotates the
sprite image), so pixels of turning vehicles can differ at the edges; straight vehicles,
lane lines and the background match pixel for pixel. Trajectories, the agent display
callback and observation overlays are not drawn.

Cost: lane lines are separable (row mask x column mask); each vehicle's sprite is
evaluated on a fixed-size patch around its pixel (36 x 36 px at S = 5.5) and the patches
are merged with one scatter-max (later slots win), so a frame costs about
H * W + N * patch^2 operations and no sequential loop (about 2 ms per 600 x 150 frame of
highway-v0 on a 2-core CPU, see bench/results/render.md).
"""

import dataclasses
import functools
import math
import numbers
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxhighway.constants import LANE_LENGTH, LANE_WIDTH, LENGTH, WIDTH
from jaxhighway.params import EnvConfig

# Colours (road/graphics.py::WorldSurface, vehicle/graphics.py::VehicleGraphics)
GREY = (100, 100, 100)
WHITE = (255, 255, 255)
RED = (255, 100, 100)
GREEN = (50, 200, 0)
BLUE = (100, 200, 255)
OUTLINE = (60, 60, 60)  # VehicleGraphics.BLACK
EGO_COLOR = GREEN
TRAFFIC_COLOR = BLUE
CRASHED_COLOR = RED

# Lane markings (road/graphics.py::LaneGraphics)
STRIPE_SPACING = 4.33  # [m]
STRIPE_LENGTH = 3.0  # [m]
STRIPE_WIDTH = 0.3  # [m]

# Vehicle sprite (vehicle/graphics.py::VehicleGraphics.display)
TIRE_LENGTH = 1.0  # [m]
HEADLIGHT_LENGTH, HEADLIGHT_WIDTH = 0.72, 0.6  # [m]
STRAIGHT_HEADING = 2 * math.pi / 180  # [rad] smaller headings are drawn as 0

# highway-env's defaults (envs/common/abstract.py::AbstractEnv.default_config)
DEFAULT_WIDTH, DEFAULT_HEIGHT = 600, 150
DEFAULT_SCALING = 5.5
DEFAULT_CENTERING = (0.3, 0.5)
MAX_SIZE = 8192  # [px] largest width/height accepted


def lighten(color: tuple[int, ...], ratio: float = 0.68) -> tuple[int, ...]:
    """Source: vehicle/graphics.py::VehicleGraphics.lighten"""
    return tuple(min(int(c / ratio), 255) for c in color)


@dataclasses.dataclass(frozen=True)
class Camera:
    """Static frame layout (hashable; a static argument of the jitted kernel).

    Attributes:
        width, height: frame size [px].
        scaling: [px/m].
        centering: (cx, cy), the focus position as fractions of (width, height).
        lanes_count: number of lanes.
        controlled: slots of the controlled vehicles (the camera follows one of them).
    """

    width: int
    height: int
    scaling: float
    centering: tuple[float, float]
    lanes_count: int
    controlled: tuple[int, ...]

    def pix(self, length: float) -> int:
        """A length [m] in pixels, truncated (WorldSurface.pix)."""
        return int(length * self.scaling)

    @property
    def line_width(self) -> int:
        """Lane line width [px] (LaneGraphics.draw_stripes)."""
        return max(self.pix(STRIPE_WIDTH), 1)

    @property
    def lines(self) -> tuple[tuple[float, bool], ...]:
        """(y [m], striped) of every lane line: continuous left edge of lane 0, striped
        left sides of lanes 1.., continuous right edge of the last lane
        (road/road.py::RoadNetwork.straight_road_network line types)."""
        n = self.lanes_count
        left = tuple((LANE_WIDTH * k - LANE_WIDTH / 2, k > 0) for k in range(n))
        return (*left, (LANE_WIDTH * (n - 1) + LANE_WIDTH / 2, False))

    @property
    def sprite(self) -> dict[str, tuple[int, int, int, int]]:
        """Integer sprite rectangles (x, y, w, h) [px] in a square sprite of side
        pix(LENGTH + 2 TIRE_LENGTH), as VehicleGraphics.display builds them."""
        side = LENGTH + 2 * TIRE_LENGTH
        pix = self.pix
        x_light = pix(TIRE_LENGTH + LENGTH - HEADLIGHT_LENGTH)
        return {
            "body": (pix(TIRE_LENGTH), pix(side / 2 - WIDTH / 2), pix(LENGTH), pix(WIDTH)),
            "light_left": (x_light, pix(side / 2 - (1.4 * WIDTH) / 3),
                           pix(HEADLIGHT_LENGTH), pix(HEADLIGHT_WIDTH)),
            "light_right": (x_light, pix(side / 2 + (0.6 * WIDTH) / 5),
                            pix(HEADLIGHT_LENGTH), pix(HEADLIGHT_WIDTH)),
        }  # fmt: skip

    @property
    def sprite_center(self) -> float:
        """Rotation centre of the sprite [px] (its side / 2)."""
        return self.pix(LENGTH + 2 * TIRE_LENGTH) / 2

    @property
    def patch_half(self) -> int:
        """Half side [px] of the square patch drawn around each vehicle's pixel: covers the
        body under any rotation."""
        x, y, w, h = self.sprite["body"]
        c = self.sprite_center
        reach = max(math.hypot(cx - c, cy - c) for cx in (x, x + w) for cy in (y, y + h))
        return int(math.ceil(reach)) + 2


def _check_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be a Python int (a static size), got {value!r}")
    if not 1 <= int(value) <= MAX_SIZE:
        raise ValueError(f"{name} must be in [1, {MAX_SIZE}] px, got {value!r}")
    return int(value)


def _check_float(name: str, value: Any, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a Python float (static), got {value!r}")
    value = float(value)
    if not math.isfinite(value) or (positive and value <= 0):
        raise ValueError(f"{name} must be a finite{' positive' if positive else ''} number, "
                         f"got {value!r}")  # fmt: skip
    return value


def make_camera(
    env: Any,
    width: int | None = None,
    height: int | None = None,
    scaling: float | None = None,
    centering: tuple[float, float] | None = None,
) -> Camera:
    """Validated static layout; None arguments take the env's config ("screen_width",
    "screen_height", "scaling", "centering_position") or highway-env's defaults.

    Args:
        env: a `HighwayEnv` (its config dict supplies the defaults) or an `EnvConfig`.

    Raises:
        ValueError: naming the bad argument.
    """
    if isinstance(env, EnvConfig):
        env_config, cfg = env, {}
    elif isinstance(getattr(env, "env_config", None), EnvConfig):
        env_config, cfg = env.env_config, dict(getattr(env, "config", {}) or {})
    else:
        raise ValueError(f"env must be a jaxhighway HighwayEnv or EnvConfig, got {type(env)}")
    width = cfg.get("screen_width", DEFAULT_WIDTH) if width is None else width
    height = cfg.get("screen_height", DEFAULT_HEIGHT) if height is None else height
    scaling = cfg.get("scaling", DEFAULT_SCALING) if scaling is None else scaling
    centering = cfg.get("centering_position", DEFAULT_CENTERING) if centering is None else centering
    width, height = _check_int("width", width), _check_int("height", height)
    scaling = _check_float("scaling", scaling, positive=True)
    if isinstance(centering, str) or not hasattr(centering, "__len__") or len(centering) != 2:
        raise ValueError(f"centering must be a pair (cx, cy) of floats, got {centering!r}")
    centering = tuple(_check_float("centering", c) for c in centering)
    if min(width, height) / scaling < 0.5:
        raise ValueError(f"scaling={scaling} px/m is too small for a {width}x{height} frame")
    return Camera(width, height, scaling, centering, int(env_config.lanes_count),
                  tuple(int(i) for i in env_config.controlled_index))  # fmt: skip


def render(
    state: Any,
    env: Any,
    *,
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
        env: the `HighwayEnv` (or its `EnvConfig`): lane count, controlled slots, and the
            defaults of the size arguments.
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
            `agent` out of range, or a batched state (vmap over it instead).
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
    return _render(
        position, vehicles.heading, vehicles.crashed, vehicles.is_controlled,
        jnp.asarray(agent, jnp.int32), camera,
    )  # fmt: skip


def _to_pixel(value: Array, focus: Array, offset: float, scaling: float) -> Array:
    """int((value - origin) * S) with origin = focus - offset / S, computed relative to the
    focus (float32-safe far down the road; the focus lands exactly on pixel `offset`)."""
    return jnp.trunc((value - focus) * scaling + offset).astype(jnp.int32)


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


def vehicle_patches(heading: Array, camera: Camera) -> Array:
    """(num_vehicles, P, P) int8 sprite class of each patch pixel around a vehicle's pixel:
    0 none, 1 body, 2 headlight, 3 outline. Patch pixel (i, j) is frame pixel
    (py - P/2 + i, px - P/2 + j) for a vehicle on pixel (py, px)."""
    half = camera.patch_half
    c = camera.sprite_center
    d = jnp.arange(2 * half) - half + 0.5  # pixel centre offsets from the vehicle's pixel
    h = jnp.where(jnp.abs(heading) > STRAIGHT_HEADING, heading, 0.0)
    cos, sin = jnp.cos(h)[:, None, None], jnp.sin(h)[:, None, None]
    dx, dy = d[None, None, :], d[None, :, None]
    # Frame -> sprite coordinates (the sprite is rotated by the heading, y down).
    u = jnp.floor(cos * dx + sin * dy + c)
    v = jnp.floor(-sin * dx + cos * dy + c)

    def inside(rect):
        x, y, w, hh = rect
        return (u >= x) & (u < x + w) & (v >= y) & (v < y + hh)

    rects = camera.sprite
    bx, by, bw, bh = rects["body"]
    body = inside(rects["body"])
    light = inside(rects["light_left"]) | inside(rects["light_right"])
    edge = body & ((u == bx) | (u == bx + bw - 1) | (v == by) | (v == by + bh - 1))
    # Drawing order of the sprite: body, headlights, then the outline of the body.
    return jnp.where(edge, 3, jnp.where(light, 2, jnp.where(body, 1, 0))).astype(jnp.int8)


@functools.partial(jax.jit, static_argnames=("camera",))
def _render(
    position: Array,
    heading: Array,
    crashed: Array,
    is_controlled: Array,
    agent: Array,
    camera: Camera,
) -> Array:
    s = camera.scaling
    w, h = camera.width, camera.height
    controlled = jnp.asarray(camera.controlled, jnp.int32)
    focus = position[controlled[jnp.clip(agent, 0, len(camera.controlled) - 1)]]
    cx, cy = camera.centering

    # Road: grey, white lane lines.
    lines = road_layer(focus, camera)

    # Vehicles: each one's sprite classes on a fixed-size patch around its pixel. Painter's
    # order (later slots on top) without a sequential loop: one scatter-max of
    # code = slot * 16 + colour kind * 4 + class picks, per pixel, the last slot covering it.
    half = camera.patch_half
    n = position.shape[0]
    rel = jnp.clip(position - focus, -1e5, 1e5)  # keeps pixel indices in int32
    px = _to_pixel(rel[:, 0], 0.0, cx * w, s)
    py = _to_pixel(rel[:, 1], 0.0, cy * h, s)
    cls = vehicle_patches(heading, camera).astype(jnp.int32)  # (N, P, P)
    offsets = jnp.arange(2 * half, dtype=jnp.int32) - half
    rows = py[:, None, None] + offsets[None, :, None]
    cols = px[:, None, None] + offsets[None, None, :]
    inside = (cls > 0) & (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    index = jnp.where(inside, rows * w + cols, h * w)  # h * w: dropped
    kind = jnp.where(crashed, 0, jnp.where(is_controlled, 1, 2)).astype(jnp.int32)
    code = (jnp.arange(n, dtype=jnp.int32) * 16 + kind * 4)[:, None, None] + cls
    winner = jnp.full(h * w, -1, jnp.int32).at[index.ravel()].max(code.ravel(), mode="drop")
    # Colour id per pixel: 0 road, 1 lane line, 2 + kind * 4 + class for vehicles; then one
    # lookup in a constant table. (Materialised first: fused into the RGB lookup, the
    # road mask would be recomputed per channel, several times slower on CPU.)
    ids = jnp.where(winner.reshape(h, w) >= 0, 2 + winner.reshape(h, w) % 16, lines)
    ids = jax.lax.optimization_barrier(ids)
    return jnp.asarray(color_table())[ids]


@functools.cache
def color_table() -> np.ndarray:
    """uint8 (14, 3) RGB of each colour id: road, lane line, then (kind, class) for kinds
    crashed/controlled/traffic and classes 0 (unused), body, headlight, outline."""
    table = [GREY, WHITE]
    for color in (CRASHED_COLOR, EGO_COLOR, TRAFFIC_COLOR):
        table += [color, color, lighten(color), OUTLINE]
    return np.asarray(table, np.uint8)
