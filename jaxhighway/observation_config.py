"""The observation types' options: highway-env 1.12.1's defaults and their resolvers
(`config["observation"]`, one type each; `jaxhighway.config` resolves the
MultiAgentObservation wrapper around them)."""

import copy
import dataclasses

import numpy as np

from jaxhighway.config_checks import (
    MAX_VEHICLES,
    _bool,
    _check_keys,
    _fail,
    _int,
    _is_int,
    _is_real,
    _pair,
    _real,
)  # fmt: skip

KINEMATICS_FEATURES = (
    "presence", "x", "y", "vx", "vy", "heading", "cos_h", "sin_h",
    "cos_d", "sin_d", "long_off", "lat_off", "ang_off",
)  # fmt: skip

KINEMATICS_DEFAULTS = {
    "type": "Kinematics",
    "features": ["presence", "x", "y", "vx", "vy"],
    "vehicles_count": 5,
    "features_range": None,
    "absolute": False,
    "order": "sorted",
    "normalize": True,
    "clip": True,
    "see_behind": False,
    "observe_intentions": False,
    "include_obstacles": True,
}

TTC_DEFAULTS = {"type": "TimeToCollision", "horizon": 10}

# OccupancyGridObservation's keys (highway_env/envs/common/observation.py); None takes the
# class defaults below, as its __init__ does.
OCCUPANCY_GRID_DEFAULTS = {
    "type": "OccupancyGrid",
    "features": None,
    "grid_size": None,
    "grid_step": None,
    "features_range": None,
    "absolute": False,
    "align_to_vehicle_axes": False,
    "clip": True,
    "as_image": False,
}
OCCUPANCY_GRID_FEATURES = (*KINEMATICS_FEATURES, "on_road")
OCCUPANCY_GRID_CLASS_DEFAULTS = {
    "features": ["presence", "vx", "vy", "on_road"],
    "grid_size": [[-27.5, 27.5], [-27.5, 27.5]],  # [m] [[x_min, x_max], [y_min, y_max]]
    "grid_step": [5.0, 5.0],  # [m]
    # Set at the first observe() when features_range is falsy: 2 x Vehicle.MAX_SPEED.
    "features_range": {"vx": [-80.0, 80.0], "vy": [-80.0, 80.0]},
}
# Kinematics keys that highway-env's OccupancyGridObservation takes through **kwargs and
# ignores (its documented example config passes vehicles_count): accepted, no effect.
OCCUPANCY_GRID_IGNORED = tuple(k for k in KINEMATICS_DEFAULTS if k not in OCCUPANCY_GRID_DEFAULTS)
# LidarObservation's keys (highway_env/envs/common/observation.py); its **kwargs swallow
# the same Kinematics keys as OccupancyGrid's.
LIDAR_DEFAULTS = {"type": "LidarObservation", "cells": 16, "maximum_range": 60, "normalize": True}
MAX_LIDAR_CELLS = 2**12
# Bounds that keep the arrays finite: cells per layer, layers, and waypoints per lane of
# the on_road layer (2 x 100 m / min(grid_step)).
MAX_GRID_CELLS = 2**20
MAX_GRID_FEATURES = 64
MAX_ROAD_WAYPOINTS = 2**16

# GrayscaleObservation's keys; highway-env's __init__ requires the first three (no
# defaults), and scaling / centering_position None take the env config's.
GRAYSCALE_DEFAULTS = {
    "type": "GrayscaleObservation",
    "observation_shape": None,
    "stack_size": None,
    "weights": None,
    "scaling": None,
    "centering_position": None,
}
GRAYSCALE_REQUIRED = ("observation_shape", "stack_size", "weights")
# highway-env's documented example (its SB3 CnnPolicy script): 128 x 64 px, 4 frames.
GRAYSCALE_EXAMPLE = {
    "type": "GrayscaleObservation",
    "observation_shape": (128, 64),  # a tuple: highway-env concatenates it to one
    "stack_size": 4,
    "weights": [0.2989, 0.5870, 0.1140],
    "scaling": 1.75,
}
MAX_FRAME_SIDE = 4096  # [px]
MAX_STACK = 64


@dataclasses.dataclass(frozen=True)
class GrayscaleConfig:
    """The GrayscaleObservation's options (static), resolved from highway-env's keys.

    Attributes:
        width, height: frame size [px] (`observation_shape` = (width, height)).
        stack_size: frames kept, the newest last.
        weights: (r, g, b) weights of the gray level, clip(rgb . weights, 0, 255) as
            uint8 (truncated).
        scaling: [px/m]; centering: (cx, cy) the observer's position as fractions of
            the frame (the env config's `scaling` and `centering_position` unless set).
    """

    width: int
    height: int
    stack_size: int
    weights: tuple[float, float, float]
    scaling: float
    centering: tuple[float, float]

    @property
    def shape(self) -> tuple[int, int, int]:
        """(stack_size, width, height): highway-env's x-major frames."""
        return (self.stack_size, self.width, self.height)


def grayscale_config(obs: dict, cfg: dict) -> GrayscaleConfig:
    """The `GrayscaleConfig` of a resolved observation dict `obs` in env config `cfg`."""
    width, height = obs["observation_shape"]
    scaling = obs["scaling"] if obs["scaling"] is not None else cfg["scaling"]
    centering = obs["centering_position"] or cfg["centering_position"]
    return GrayscaleConfig(
        width=int(width), height=int(height), stack_size=int(obs["stack_size"]),
        weights=tuple(float(w) for w in obs["weights"]), scaling=float(scaling),
        centering=(float(centering[0]), float(centering[1])),
    )  # fmt: skip


# The types every road-network scenario has (exit-v0 adds ExitObservation).
NETWORK_OBSERVATION_TYPES = (
    "Kinematics", "TimeToCollision", "OccupancyGrid", "GrayscaleObservation",
    "LidarObservation",
)  # fmt: skip

# highway-env's type names, to tell an unsupported type from a misspelt one.
HIGHWAY_ENV_OBSERVATIONS = (
    "Kinematics", "TimeToCollision", "OccupancyGrid", "KinematicsGoal",
    "GrayscaleObservation", "AttributesObservation", "MultiAgentObservation",
    "TupleObservation", "LidarObservation", "ExitObservation",
)  # fmt: skip


def _resolve_kinematics(inner: dict) -> dict:
    where = "observation"
    _check_keys(inner, KINEMATICS_DEFAULTS, where)
    cfg = {**copy.deepcopy(KINEMATICS_DEFAULTS), **inner}
    features = cfg["features"]
    if features is None or (isinstance(features, list | tuple) and len(features) == 0):
        features = list(KINEMATICS_DEFAULTS["features"])  # `features or self.FEATURES`
    if isinstance(features, str) or not isinstance(features, list | tuple):
        _fail(
            where,
            "features",
            features,
            f"it must be a list of names from {list(KINEMATICS_FEATURES)}",
        )
    bad = [f for f in features if f not in KINEMATICS_FEATURES]
    if bad:
        _fail(where, "features", features,
              f"unknown feature(s) {bad}; allowed: {list(KINEMATICS_FEATURES)}")  # fmt: skip
    cfg["features"] = list(features)
    _int(cfg, "vehicles_count", 2, MAX_VEHICLES, where)
    for key in ("absolute", "normalize", "clip", "see_behind", "observe_intentions",
                "include_obstacles"):  # fmt: skip
        cfg[key] = _bool(cfg, key, where)
    if cfg["order"] != "sorted":
        if cfg["order"] == "shuffled":
            raise NotImplementedError("observation order='shuffled' is not supported; use 'sorted'")
        _fail(where, "order", cfg["order"], "allowed: 'sorted' (highway-env also has 'shuffled')")
    fr = cfg["features_range"]
    if fr is not None:
        if not isinstance(fr, dict):
            _fail(where, "features_range", fr, "it must be None or a dict {feature: [lo, hi]}")
        for name in fr:
            if name not in KINEMATICS_FEATURES:
                allowed = list(KINEMATICS_FEATURES)
                _fail(where, "features_range", fr, f"unknown feature {name!r}; allowed: {allowed}")
        # highway-env's `if not self.features_range` gives {} its default ranges too.
        cfg["features_range"] = {k: _pair(fr, k, "observation features_range") for k in fr} or None
    return cfg


def _resolve_ttc(inner: dict) -> dict:
    where = "observation"
    _check_keys(inner, TTC_DEFAULTS, where)
    cfg = {**copy.deepcopy(TTC_DEFAULTS), **inner}
    cfg["horizon"] = _real(cfg, "horizon", positive=True, where=where)
    return cfg


def _resolve_occupancy_grid(inner: dict) -> dict:
    where = "observation"
    _check_keys(inner, {**OCCUPANCY_GRID_DEFAULTS, **dict.fromkeys(OCCUPANCY_GRID_IGNORED)},
                where)  # fmt: skip
    cfg = {**copy.deepcopy(OCCUPANCY_GRID_DEFAULTS), **inner}
    for key in ("absolute", "align_to_vehicle_axes", "clip", "as_image"):
        cfg[key] = _bool(cfg, key, where)
    if cfg["absolute"]:  # highway-env raises the same from observe()
        raise NotImplementedError(
            "observation absolute=True: highway-env's OccupancyGrid raises NotImplementedError"
        )
    features = cfg["features"]
    if features is None:  # `features if features is not None else self.FEATURES`
        features = list(OCCUPANCY_GRID_CLASS_DEFAULTS["features"])
    allowed = list(OCCUPANCY_GRID_FEATURES)
    if (
        isinstance(features, str)
        or not isinstance(features, list | tuple)
        or not 1 <= len(features) <= MAX_GRID_FEATURES
    ):
        _fail(where, "features", features,
              f"it must be a list of 1 to {MAX_GRID_FEATURES} names from {allowed}")  # fmt: skip
    bad = [f for f in features if f not in OCCUPANCY_GRID_FEATURES]
    if bad:
        _fail(where, "features", features, f"unknown feature(s) {bad}; allowed: {allowed}")
    cfg["features"] = list(features)
    size = cfg["grid_size"]
    if size is None:
        size = copy.deepcopy(OCCUPANCY_GRID_CLASS_DEFAULTS["grid_size"])
    if isinstance(size, str | bytes | dict) or not hasattr(size, "__len__") or len(size) != 2:
        _fail(where, "grid_size", size, "it must be [[x_min, x_max], [y_min, y_max]] [m]")
    rows = [_pair({"grid_size": row}, "grid_size", where) for row in size]
    if any(lo >= hi for lo, hi in rows):
        allowed = (
            "each axis must be [min, max] with min < max [m]: [[x_min, x_max], [y_min, y_max]]"
        )
        _fail(where, "grid_size", size, allowed)
    cfg["grid_size"] = rows
    step = cfg["grid_step"]
    if step is None:
        step = list(OCCUPANCY_GRID_CLASS_DEFAULTS["grid_step"])
    step = _pair({"grid_step": step}, "grid_step", where, distinct=False)
    if not all(v > 0 for v in step):
        _fail(where, "grid_step", step, "it must be [step_x, step_y], two numbers > 0 [m]")
    cfg["grid_step"] = step
    cells = [int(np.floor((hi - lo) / s)) for (lo, hi), s in zip(rows, step, strict=True)]
    if min(cells) < 1 or cells[0] * cells[1] > MAX_GRID_CELLS:
        allowed = (
            f"grid_size / grid_step gives {cells[0]} x {cells[1]} cells; each axis needs at "
            f"least one cell (step <= max - min) and at most {MAX_GRID_CELLS} cells in all"
        )
        _fail(where, "grid_step", step, allowed)
    if "on_road" in features and 200 / min(step) > MAX_ROAD_WAYPOINTS:
        allowed = (
            f"the on_road layer samples each lane every min(grid_step) m over 200 m: at most "
            f"{MAX_ROAD_WAYPOINTS} waypoints, so min(grid_step) >= {200 / MAX_ROAD_WAYPOINTS:.4g}"
        )
        _fail(where, "grid_step", step, allowed)
    fr = cfg["features_range"]
    if fr is not None and not isinstance(fr, dict):
        _fail(where, "features_range", fr, "it must be None or a dict {feature: [lo, hi]}")
    if not fr:  # highway-env's `if not self.features_range`: its default ranges
        fr = copy.deepcopy(OCCUPANCY_GRID_CLASS_DEFAULTS["features_range"])
    for name in fr:
        if name not in KINEMATICS_FEATURES:
            _fail(where, "features_range", fr,
                  f"unknown feature {name!r}; allowed: {list(KINEMATICS_FEATURES)}")  # fmt: skip
    cfg["features_range"] = {k: _pair(fr, k, "observation features_range") for k in fr}
    return cfg


def _resolve_lidar(inner: dict) -> dict:
    where = "observation"
    ignored = {k: 0 for k in KINEMATICS_DEFAULTS if k not in LIDAR_DEFAULTS}
    _check_keys(inner, {**LIDAR_DEFAULTS, **ignored}, where)
    cfg = {**copy.deepcopy(LIDAR_DEFAULTS), **inner}
    cfg["cells"] = _int(cfg, "cells", 1, MAX_LIDAR_CELLS, where)
    cfg["maximum_range"] = _real(cfg, "maximum_range", positive=True, where=where)
    cfg["normalize"] = _bool(cfg, "normalize", where)
    return cfg


def _resolve_grayscale(inner: dict) -> dict:
    where = "observation"
    _check_keys(inner, GRAYSCALE_DEFAULTS, where)
    cfg = {**copy.deepcopy(GRAYSCALE_DEFAULTS), **inner}
    missing = [k for k in GRAYSCALE_REQUIRED if cfg[k] is None]
    if missing:
        raise ValueError(
            f"observation GrayscaleObservation needs {missing} (highway-env has no defaults "
            f"for {list(GRAYSCALE_REQUIRED)}); for example {GRAYSCALE_EXAMPLE}"
        )
    shape = cfg["observation_shape"]
    if (
        isinstance(shape, str | bytes | dict)
        or not hasattr(shape, "__len__")
        or len(shape) != 2
        or not all(_is_int(v) and 1 <= v <= MAX_FRAME_SIDE for v in shape)
    ):
        _fail(where, "observation_shape", shape,
              f"it must be [width, height], two ints in [1, {MAX_FRAME_SIDE}] [px]")  # fmt: skip
    cfg["observation_shape"] = [int(v) for v in shape]
    cfg["stack_size"] = _int(cfg, "stack_size", 1, MAX_STACK, where)
    weights = cfg["weights"]
    if (
        isinstance(weights, str | bytes | dict)
        or not hasattr(weights, "__len__")
        or len(weights) != 3
        or not all(_is_real(w) for w in weights)
    ):
        _fail(where, "weights", weights, "it must be [r, g, b], three finite numbers")
    cfg["weights"] = [float(w) for w in weights]
    if cfg["scaling"] is not None:
        cfg["scaling"] = _real(cfg, "scaling", positive=True, where=where)
    if cfg["centering_position"] is not None:
        cfg["centering_position"] = _pair(cfg, "centering_position", where, distinct=False)
    return cfg


# highway-env type name -> resolver of its options.
OBSERVATION_TYPES = {
    "Kinematics": _resolve_kinematics,
    "ExitObservation": _resolve_kinematics,
    "TimeToCollision": _resolve_ttc,
    "OccupancyGrid": _resolve_occupancy_grid,
    "LidarObservation": _resolve_lidar,
    "GrayscaleObservation": _resolve_grayscale,
}
