"""highway-env config dicts: defaults, resolution and validation.

Port of `default_config()` in highway_env/envs/common/abstract.py and envs/highway_env.py
(highway-env 1.12.1); the observation and action types' options are in
`jaxhighway.observation_config` and `jaxhighway.action_config`, the value checks they
share in `jaxhighway.config_checks`. `resolve_config` takes
the same nested dict as highway-env's `configure()`, fills in the defaults and checks every
value before anything is traced: a value highway-env would reject, or one that cannot give
a finite simulation, raises a `ValueError` naming the key and its allowed values; an option
of highway-env's that jaxhighway does not implement raises `NotImplementedError`.
"""

import copy
from typing import Any

from jaxhighway.action_config import (  # noqa: F401  (re-exported)
    ACTION_TYPES,
    DISCRETE_META_DEFAULTS,
    HIGHWAY_ENV_ACTIONS,
)  # fmt: skip
from jaxhighway.behaviors import resolve_traffic
from jaxhighway.config_checks import (  # noqa: F401  (re-exported for the scenarios)
    MAX_FRAMES_PER_STEP,
    MAX_LANES,
    MAX_VEHICLES,
    _bool,
    _check_keys,
    _fail,
    _int,
    _is_int,
    _is_real,
    _pair,
    _real,
    _type_dict,
    _unsupported,
)  # fmt: skip
from jaxhighway.observation_config import (  # noqa: F401  (re-exported)
    HIGHWAY_ENV_OBSERVATIONS,
    KINEMATICS_DEFAULTS,
    KINEMATICS_FEATURES,
    OBSERVATION_TYPES,
)  # fmt: skip

IDM_VEHICLE = "highway_env.vehicle.behavior.IDMVehicle"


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


BOOL_KEYS = (
    "normalize_reward", "offroad_terminal", "show_trajectories", "render_agent",
    "manual_control", "real_time_rendering", "neighbour_vehicles_connected_lanes",
)  # fmt: skip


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
