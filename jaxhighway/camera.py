"""The renderer's static frame layout: frame size, scaling, centering and the sprites'
pixel rectangles, validated from an env's config. Port of highway_env/road/graphics.py::
WorldSurface (its `pix`) and the sizes of LaneGraphics, VehicleGraphics.display and
RoadObjectGraphics.display (highway-env 1.12.1); `jaxhighway.render` draws with it.
"""

import dataclasses
import math
import numbers
from typing import Any

from jaxhighway.constants import LANE_WIDTH, LENGTH, WIDTH
from jaxhighway.params import EnvConfig
from jaxhighway.road_lines import STRIPE_SPACING

STRIPE_WIDTH = 0.3  # [m] road/graphics.py::LaneGraphics

# Vehicle sprite (vehicle/graphics.py::VehicleGraphics.display)
TIRE_LENGTH = 1.0  # [m]
HEADLIGHT_LENGTH, HEADLIGHT_WIDTH = 0.72, 0.6  # [m]

# Obstacles (vehicle/objects.py::RoadObject.LENGTH, WIDTH)
OBSTACLE_LENGTH = OBSTACLE_WIDTH = 2.0  # [m]

# highway-env's defaults (envs/common/abstract.py::AbstractEnv.default_config)
DEFAULT_WIDTH, DEFAULT_HEIGHT = 600, 150
DEFAULT_SCALING = 5.5
DEFAULT_CENTERING = (0.3, 0.5)
MAX_SIZE = 8192  # [px] largest width/height accepted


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
    def stripes_count(self) -> int:
        """Stripes drawn per lane side (LaneGraphics.display): they cover
        stripes_count * 4.33 m of the lane around the frame."""
        return int(2 * (self.height + self.width) / (STRIPE_SPACING * self.scaling))

    @property
    def obstacle_sprite(self) -> tuple[int, int, int, int]:
        """Obstacle rectangle (x, y, w, h) [px] in its square sprite of side
        pix(OBSTACLE_LENGTH) (RoadObjectGraphics.display)."""
        pix = self.pix
        return (0, pix(OBSTACLE_LENGTH / 2 - OBSTACLE_WIDTH / 2), pix(OBSTACLE_LENGTH),
                pix(OBSTACLE_WIDTH))  # fmt: skip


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
        env: a `HighwayEnv` or `NetworkEnv` (its config dict supplies the defaults) or an
            `EnvConfig`.

    Raises:
        ValueError: naming the bad argument.
    """
    if isinstance(env, EnvConfig):
        env_config, cfg = env, {}
    elif isinstance(getattr(env, "env_config", None), EnvConfig):
        env_config, cfg = env.env_config, dict(getattr(env, "config", {}) or {})
    else:
        raise ValueError(f"env must be a jaxhighway HighwayEnv, NetworkEnv or EnvConfig, got "
                         f"{type(env)}")  # fmt: skip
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
