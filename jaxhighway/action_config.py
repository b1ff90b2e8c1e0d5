"""The action types' options: highway-env 1.12.1's defaults and their resolvers
(`config["action"]`, one type each; `jaxhighway.config` resolves the MultiAgentAction
wrapper around them)."""

import copy

import numpy as np

from jaxhighway.config_checks import (
    _bool,
    _check_keys,
    _fail,
    _int,
    _is_real,
    _pair,
)  # fmt: skip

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

# The action types of one vehicle (each also inside MultiAgentAction).
VEHICLE_ACTION_TYPES = ("DiscreteMetaAction", "ContinuousAction", "DiscreteAction")
HIGHWAY_ENV_ACTIONS = (
    "DiscreteMetaAction",
    "DiscreteAction",
    "ContinuousAction",
    "MultiAgentAction",
)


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


# highway-env type name -> resolver of its options.
ACTION_TYPES = {
    "DiscreteMetaAction": _resolve_discrete_meta,
    "ContinuousAction": _resolve_continuous,
    "DiscreteAction": _resolve_continuous,
}
