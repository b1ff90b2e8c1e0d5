"""highway-env config dicts: defaults, resolution and validation.

Port of `default_config()` in highway_env/envs/common/abstract.py and envs/highway_env.py
and of the observation/action types' options (highway-env 1.12.1). `resolve_config` takes
the same nested dict as highway-env's `configure()`, fills in the defaults and checks every
value before anything is traced: a value highway-env would reject, or one that cannot give
a finite simulation, raises a `ValueError` naming the key and its allowed values; an option
of highway-env's that jaxhighway does not implement raises `NotImplementedError`.
"""

import copy
import math
from typing import Any

import numpy as np

from jaxhighway.behaviors import mixed_traffic, resolve_traffic

IDM_VEHICLE = "highway_env.vehicle.behavior.IDMVehicle"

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

DISCRETE_META_DEFAULTS = {
    "type": "DiscreteMetaAction",
    "longitudinal": True,
    "lateral": True,
    "target_speeds": [20.0, 25.0, 30.0],
}

# ContinuousAction's keys (highway_env/envs/common/action.py); None ranges take the class
# defaults ACCELERATION_RANGE (-5, 5) m/s2 and STEERING_RANGE (-pi/4, pi/4) rad.
CONTINUOUS_DEFAULTS = {
    "type": "ContinuousAction",
    "acceleration_range": None,
    "steering_range": None,
    "speed_range": None,
    "longitudinal": True,
    "lateral": True,
    "dynamical": False,
    "clip": True,
}
DISCRETE_ACTION_DEFAULTS = {**CONTINUOUS_DEFAULTS, "type": "DiscreteAction", "actions_per_axis": 3}
# At most this many discrete actions (actions_per_axis ** 2, an action table on device).
MAX_DISCRETE_ACTIONS = 2**16

# Keys of jaxhighway's own (not highway-env's), with their defaults.
EXTRA_DEFAULTS = {
    # When a multi-agent episode ends: "agent_0" (as highway-env: agent 0 crashed or
    # off-road-terminal), "any" or "all" controlled vehicles done.
    "multi_agent_termination": "agent_0",
    # Traffic drawn from several of highway-env's behaviour classes: None (every vehicle
    # is `other_vehicles_type`) or {class name: weight} (see `jaxhighway.behaviors`).
    "other_vehicles_mixture": None,
    # Whether the linear traffic classes draw their parameters at reset (highway-env's
    # randomize_behavior): None for the scenario's own choice (highway-v0: True), False
    # to keep each class's parameters (so Aggressive and Defensive drivers differ).
    "randomize_behavior": None,
}
TERMINATION_MODES = ("agent_0", "any", "all")

HIGHWAY_DEFAULTS: dict[str, Any] = {
    "observation": {"type": "Kinematics"},
    "action": {"type": "DiscreteMetaAction"},
    "simulation_frequency": 15,
    "policy_frequency": 1,
    "other_vehicles_type": IDM_VEHICLE,
    "screen_width": 600,
    "screen_height": 150,
    "centering_position": [0.3, 0.5],
    "scaling": 5.5,
    "show_trajectories": False,
    "render_agent": True,
    "offscreen_rendering": True,
    "manual_control": False,
    "real_time_rendering": False,
    "neighbour_vehicles_connected_lanes": False,
    "lanes_count": 4,
    "vehicles_count": 50,
    "controlled_vehicles": 1,
    "initial_lane_id": None,
    "duration": 40,
    "ego_spacing": 2,
    "vehicles_density": 1,
    "collision_reward": -1,
    "right_lane_reward": 0.1,
    "high_speed_reward": 0.4,
    "lane_change_reward": 0,
    "reward_speed_range": [20, 30],
    "normalize_reward": True,
    "offroad_terminal": False,
}
FAST_OVERRIDES = {
    "simulation_frequency": 5,
    "lanes_count": 3,
    "vehicles_count": 20,
    "duration": 30,
    "ego_spacing": 1.5,
}
RENDER_ONLY_KEYS = (
    "screen_width", "screen_height", "centering_position", "scaling",
    "show_trajectories", "render_agent", "offscreen_rendering", "real_time_rendering",
)  # fmt: skip


# highway-env's type names, to tell an unsupported type from a misspelt one.
HIGHWAY_ENV_OBSERVATIONS = (
    "Kinematics", "TimeToCollision", "OccupancyGrid", "KinematicsGoal",
    "GrayscaleObservation", "AttributesObservation", "MultiAgentObservation",
    "TupleObservation", "LidarObservation", "ExitObservation",
)  # fmt: skip
HIGHWAY_ENV_ACTIONS = (
    "DiscreteMetaAction",
    "DiscreteAction",
    "ContinuousAction",
    "MultiAgentAction",
)

BOOL_KEYS = (
    "normalize_reward", "offroad_terminal", "show_trajectories", "render_agent",
    "manual_control", "real_time_rendering", "neighbour_vehicles_connected_lanes",
)  # fmt: skip

# Bounds that keep one env's arrays finite in size: the neighbour index packs slot ids in
# 16 bits; the frame loop is unrolled into a scan of this many frames per env step.
MAX_VEHICLES = 2**15 - 1
MAX_LANES = 256
MAX_FRAMES_PER_STEP = 1000


def multi_agent_config(
    controlled_vehicles: int = 3, vehicles_count: int | None = 10, env_id: str = "highway-v0"
) -> dict:
    """highway-env config of K controlled vehicles with MultiAgentAction and
    MultiAgentObservation around `env_id`'s default action and observation (defaults: the
    3 + 10 highway setup; roundabout-v0's wraps its absolute Kinematics and [0, 8, 16]
    m/s speeds). `vehicles_count=None` leaves the traffic to the scenario (merge-v0 and
    roundabout-v0 have no such key)."""
    from jaxhighway.scenarios import scenario_of

    defaults = scenario_of(env_id).default_config(env_id)
    config = {
        "controlled_vehicles": controlled_vehicles,
        "action": {"type": "MultiAgentAction", "action_config": defaults["action"]},
        "observation": {
            "type": "MultiAgentObservation",
            "observation_config": defaults["observation"],
        },
    }
    if vehicles_count is not None:
        config["vehicles_count"] = vehicles_count
    return config


# --------------------------------------------------------------------------- value checks
def _fail(where: str, key: str, value: Any, allowed: str):
    raise ValueError(f"{where}[{key!r}]={value!r} is not allowed; {allowed}")


def _is_int(v: Any) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool | np.bool_)


def _is_real(v: Any) -> bool:
    """A finite int or float (not a bool, not NaN or infinite)."""
    ok = isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)
    return ok and math.isfinite(float(v))


def _int(cfg: dict, key: str, lo: int, hi: int, where: str = "config") -> int:
    value = cfg[key]
    if not (_is_int(value) and lo <= value <= hi):
        _fail(where, key, value, f"it must be an int in [{lo}, {hi}]")
    return int(value)


def _real(cfg: dict, key: str, positive: bool = False, where: str = "config") -> float:
    value = cfg[key]
    if not (_is_real(value) and (not positive or value > 0)):
        _fail(where, key, value, f"it must be a finite number{' > 0' if positive else ''}")
    return float(value)


def _bool(cfg: dict, key: str, where: str = "config", none: bool = False) -> bool | None:
    """A bool (or the ints 0 and 1); strings such as "False" are refused, not truthy."""
    value = cfg[key]
    if none and value is None:
        return None
    if isinstance(value, bool | np.bool_) or (_is_int(value) and value in (0, 1)):
        return bool(value)
    return _fail(where, key, value, f"it must be True or False{' or None' if none else ''}")


def _pair(cfg: dict, key: str, where: str = "config", distinct: bool = True) -> list[float]:
    """Two finite numbers (different ones with `distinct`: a range [low, high])."""
    value = cfg[key]
    if (
        isinstance(value, str | bytes | dict)
        or not hasattr(value, "__len__")
        or len(value) != 2
        or not all(_is_real(v) for v in value)
        or (distinct and value[0] == value[1])
    ):
        what = "[low, high]: two different finite numbers" if distinct else "two finite numbers"
        _fail(where, key, value, f"it must be {what}")
    return [float(v) for v in value]


def _check_keys(given: dict, allowed: dict, where: str) -> None:
    unknown = sorted(set(given) - set(allowed), key=str)
    if unknown:
        raise ValueError(f"unknown {where} key(s) {unknown}; allowed keys: {sorted(allowed)}")


def _type_dict(value: Any, where: str, known: tuple[str, ...]) -> dict:
    """A copy of an observation/action config dict, checked to name a type."""
    if not isinstance(value, dict) or not isinstance(value.get("type"), str):
        raise ValueError(
            f"{where} must be a dict with a 'type' key (one of {list(known)}); got {value!r}"
        )
    return copy.deepcopy(dict(value))


def _unsupported(where: str, kind: str, known: tuple[str, ...], supported: str):
    if kind not in known:
        raise ValueError(f"unknown {where} type {kind!r}; highway-env's types: {list(known)}")
    raise NotImplementedError(f"{where} type {kind!r} is not supported yet; supported: {supported}")


# --------------------------------------------------------------------------- observation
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


# --------------------------------------------------------------------------- action
def _resolve_discrete_meta(inner: dict) -> dict:
    where = "action"
    _check_keys(inner, DISCRETE_META_DEFAULTS, where)
    cfg = {**copy.deepcopy(DISCRETE_META_DEFAULTS), **inner}
    cfg["lateral"], cfg["longitudinal"] = (
        _bool(cfg, "lateral", where),
        _bool(cfg, "longitudinal", where),
    )
    if not (cfg["lateral"] or cfg["longitudinal"]):
        raise ValueError("action: 'lateral' and 'longitudinal' cannot both be False")
    ts = cfg["target_speeds"]
    if ts is None:  # MDPVehicle.DEFAULT_TARGET_SPEEDS
        ts = list(DISCRETE_META_DEFAULTS["target_speeds"])
    if (
        isinstance(ts, str | bytes | dict)
        or not hasattr(ts, "__len__")
        or len(ts) < 2
        or not all(_is_real(v) for v in ts)
        or ts[0] == ts[-1]
    ):
        _fail(where, "target_speeds", ts,
              "it must be a list of >= 2 finite speeds [m/s] whose first and last differ "
              "(MDPVehicle.speed_to_index maps speeds linearly between them)")  # fmt: skip
    cfg["target_speeds"] = [float(v) for v in ts]
    return cfg


def _resolve_continuous(inner: dict) -> dict:
    """ContinuousAction's options (also DiscreteAction's, with `actions_per_axis`)."""
    where = "action"
    discrete = inner["type"] == "DiscreteAction"
    defaults = DISCRETE_ACTION_DEFAULTS if discrete else CONTINUOUS_DEFAULTS
    _check_keys(inner, defaults, where)
    cfg = {**copy.deepcopy(defaults), **inner}
    for key in ("longitudinal", "lateral", "dynamical", "clip"):
        cfg[key] = _bool(cfg, key, where)
    if not (cfg["lateral"] or cfg["longitudinal"]):  # highway-env raises the same
        raise ValueError("Either longitudinal and/or lateral control must be enabled")
    if cfg["dynamical"]:
        raise NotImplementedError(
            "action dynamical=True (highway-env's BicycleVehicle, with tyre friction) is not "
            "supported yet; dynamical=False drives the kinematic Vehicle"
        )
    # highway-env takes `range if range else default`: None and () give the default.
    defaults_of = {"acceleration_range": (-5.0, 5.0), "steering_range": (-np.pi / 4, np.pi / 4)}
    for key, default in defaults_of.items():
        cfg[key] = _pair(cfg, key, where) if cfg[key] else [float(v) for v in default]
    if cfg["speed_range"]:
        cfg["speed_range"] = _pair(cfg, "speed_range", where, distinct=False)
        if cfg["speed_range"][0] > cfg["speed_range"][1]:
            _fail(where, "speed_range", cfg["speed_range"], "it must be [min speed, max speed]")
    else:
        cfg["speed_range"] = None
    if cfg["type"] == "DiscreteAction":
        size = 2 if cfg["lateral"] and cfg["longitudinal"] else 1
        most = int(MAX_DISCRETE_ACTIONS ** (1 / size))
        cfg["actions_per_axis"] = _int(cfg, "actions_per_axis", 1, most, where)
    return cfg


# highway-env type name -> resolver of its options, for each of the two config dicts.
OBSERVATION_TYPES = {
    "Kinematics": _resolve_kinematics,
    "ExitObservation": _resolve_kinematics,
    "TimeToCollision": _resolve_ttc,
    "OccupancyGrid": _resolve_occupancy_grid,
    "LidarObservation": _resolve_lidar,
}
ACTION_TYPES = {
    "DiscreteMetaAction": _resolve_discrete_meta,
    "ContinuousAction": _resolve_continuous,
    "DiscreteAction": _resolve_continuous,
}


def _resolve_typed(value: Any, where: str, wrapper: str, inner_key: str, default: str,
                   known: tuple[str, ...], resolvers: dict) -> dict:  # fmt: skip
    """An observation or action config dict, resolved by the resolver of its type; the
    multi-agent wrapper type (`wrapper`, holding `inner_key`) is resolved around it."""
    cfg = _type_dict(value, f"config[{where!r}]", known)
    if cfg["type"] == wrapper:
        _check_keys(cfg, {"type": 0, inner_key: 0}, where)
        inner = _type_dict(cfg.get(inner_key, {"type": default}), f"{where}[{inner_key!r}]", known)
        if inner["type"] == wrapper:
            raise ValueError(f"{where} {inner_key} cannot itself be a {wrapper}")
        resolved = _resolve_typed(inner, where, wrapper, inner_key, default, known, resolvers)
        return {"type": wrapper, inner_key: resolved}
    if cfg["type"] not in resolvers:
        supported = ", ".join(repr(t) for t in resolvers)
        _unsupported(where, cfg["type"], known, f"{supported} (optionally inside {wrapper!r})")
    return resolvers[cfg["type"]](cfg)


def _resolve_observation(value: Any) -> dict:
    return _resolve_typed(value, "observation", "MultiAgentObservation", "observation_config",
                          "Kinematics", HIGHWAY_ENV_OBSERVATIONS, OBSERVATION_TYPES)  # fmt: skip


def _resolve_action(value: Any) -> dict:
    return _resolve_typed(value, "action", "MultiAgentAction", "action_config",
                          "DiscreteMetaAction", HIGHWAY_ENV_ACTIONS, ACTION_TYPES)  # fmt: skip


# --------------------------------------------------------------------------- env config
def resolve_config(env_id: str, config: dict | None = None) -> dict:
    """Merge a highway-env style config over the env's defaults and validate it.

    Returns:
        The resolved dict (every key, defaults filled in, values normalised: bools as
        bools, a negative `initial_lane_id` counted from the last lane as Python indexing
        does in highway-env).

    Raises:
        ValueError: unknown env id or key, or a value out of its allowed range.
        NotImplementedError: a highway-env option jaxhighway does not support yet.
    """
    from jaxhighway.scenarios import scenario_of

    scenario = scenario_of(env_id)
    if config is not None and not isinstance(config, dict):
        raise ValueError(f"config must be a dict of highway-env keys or None; got {config!r}")
    cfg = resolve_common(scenario.default_config(env_id), config)
    obs = cfg["observation"]
    kind = obs.get("observation_config", obs)["type"]
    allowed = getattr(scenario, "observation_types", ("Kinematics",))
    if kind not in allowed:
        message = f"observation type {kind!r} is not available on {env_id}; allowed: " + str(
            list(allowed)
        )
        if kind == "ExitObservation":  # needs exit-v0's exit lane, in highway-env too
            raise ValueError(message)
        raise NotImplementedError(message + " (highway-env has it: not ported to this road yet)")
    act = cfg["action"]
    action_kind = act.get("action_config", act)["type"]
    allowed = getattr(scenario, "action_types", ("DiscreteMetaAction",))
    if action_kind not in allowed:
        raise NotImplementedError(
            f"action type {action_kind!r} is not available on {env_id} yet; allowed: "
            f"{list(allowed)} (highway-env has it: not ported to this road yet)"
        )
    if kind == "TimeToCollision" and action_kind != "DiscreteMetaAction":
        raise ValueError(
            f"observation type 'TimeToCollision' needs MDP vehicles (DiscreteMetaAction): "
            f"highway-env reads their speed_index and target_speeds, which a {action_kind} "
            "vehicle has not"
        )
    if kind == "TimeToCollision":
        from jaxhighway.time_to_collision import time_bins

        horizon = obs.get("observation_config", obs)["horizon"]
        if time_bins(horizon, cfg["policy_frequency"]) < 1:
            _fail("observation", "horizon", horizon,
                  "it must hold at least one env step (1 / policy_frequency s)")  # fmt: skip
    if mixed_traffic(cfg) and not getattr(scenario, "traffic_models", False):
        raise NotImplementedError(
            f"other_vehicles_type {cfg['other_vehicles_type']!r} / other_vehicles_mixture "
            f"are available on highway-v0 and highway-fast-v0; {env_id} runs "
            f"{IDM_VEHICLE!r} traffic only (not ported to this road yet)"
        )
    scenario.validate(cfg)
    return cfg


def resolve_common(defaults: dict, config: dict | None) -> dict:
    """`defaults` updated with `config`, with the keys every env shares checked (those of
    AbstractEnv, the observation/action types, the reward terms present)."""
    config = dict(config or {})
    _check_keys(config, defaults, "config")
    cfg = {**copy.deepcopy(defaults), **copy.deepcopy(config)}
    cfg["observation"] = _resolve_observation(cfg["observation"])
    cfg["action"] = _resolve_action(cfg["action"])
    if "vehicles_count" in cfg:
        _int(cfg, "vehicles_count", 0, MAX_VEHICLES - 1)
    if "controlled_vehicles" in cfg:
        _int(cfg, "controlled_vehicles", 1, MAX_VEHICLES - cfg.get("vehicles_count", 0))
    sim = _real(cfg, "simulation_frequency", positive=True)
    policy = _real(cfg, "policy_frequency", positive=True)
    if policy > sim:
        _fail("config", "policy_frequency", policy, f"it must be <= simulation_frequency ({sim})")
    if sim // policy > MAX_FRAMES_PER_STEP:
        _fail("config", "simulation_frequency", sim,
              f"at most {MAX_FRAMES_PER_STEP} frames per env step "
              f"(simulation_frequency // policy_frequency)")  # fmt: skip
    for key in cfg:
        if key.endswith("_reward") and key != "normalize_reward":
            _real(cfg, key)
    if "reward_speed_range" in cfg:
        cfg["reward_speed_range"] = _pair(cfg, "reward_speed_range")
    for key in BOOL_KEYS:
        if key in cfg:
            cfg[key] = _bool(cfg, key)
    cfg["offscreen_rendering"] = _bool(cfg, "offscreen_rendering", none=True)
    if cfg["multi_agent_termination"] not in TERMINATION_MODES:
        _fail("config", "multi_agent_termination", cfg["multi_agent_termination"],
              f"allowed: {list(TERMINATION_MODES)}")  # fmt: skip
    for key in ("screen_width", "screen_height"):
        _int(cfg, key, 1, 2**14)
    _real(cfg, "scaling", positive=True)
    cfg["centering_position"] = _pair(cfg, "centering_position", distinct=False)
    resolve_traffic(cfg, _fail)
    if cfg["offscreen_rendering"] is None:  # highway-env: render_mode != "human"
        cfg["offscreen_rendering"] = True
    if cfg["manual_control"]:
        raise NotImplementedError("manual_control=True is not supported")
    return cfg


def validate_highway(cfg: dict) -> None:
    """The checks of highway-v0's own keys (in place: `initial_lane_id` normalised)."""
    lanes = _int(cfg, "lanes_count", 1, MAX_LANES)
    for key in ("duration", "ego_spacing", "vehicles_density"):
        _real(cfg, key, positive=True)
    lane_id = cfg["initial_lane_id"]
    if lane_id is not None:
        if not (_is_int(lane_id) and -lanes <= lane_id < lanes):
            _fail("config", "initial_lane_id", lane_id,
                  f"it must be None or an int in [{-lanes}, {lanes - 1}] (negative ids count "
                  "from the last lane, as highway-env's list indexing does)")  # fmt: skip
        cfg["initial_lane_id"] = int(lane_id) % lanes
    if cfg["normalize_reward"] and (
        cfg["collision_reward"] == cfg["high_speed_reward"] + cfg["right_lane_reward"]
    ):
        _fail("config", "collision_reward", cfg["collision_reward"],
              "with normalize_reward it must differ from high_speed_reward + right_lane_reward "
              "(the normalisation divides by their difference)")  # fmt: skip


def highway_defaults(env_id: str) -> dict:
    """highway-v0's (or highway-fast-v0's) default config, jaxhighway's keys included."""
    defaults = {**copy.deepcopy(HIGHWAY_DEFAULTS), **EXTRA_DEFAULTS}
    if env_id == "highway-fast-v0":
        defaults.update(FAST_OVERRIDES)
    return defaults
