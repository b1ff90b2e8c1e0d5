"""Static configuration and dynamic parameters, resolved from highway-env config dicts.

Port of `default_config()` in highway_env/envs/common/abstract.py and envs/highway_env.py
(highway-env 1.12.1). `resolve_config` takes the same nested dict as highway-env's
`configure()`; `EnvConfig` holds what sets shapes or Python control flow (never traced),
`EnvParams` holds floats that can be changed or vmapped without retracing.
"""

import copy
import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax import Array

from jaxhighway.utils import float_dtype

ENV_IDS = ("highway-v0", "highway-fast-v0")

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

DISCRETE_META_DEFAULTS = {
    "type": "DiscreteMetaAction",
    "longitudinal": True,
    "lateral": True,
    "target_speeds": [20.0, 25.0, 30.0],
}

# Keys of jaxhighway's own (not highway-env's), with their defaults.
EXTRA_DEFAULTS = {
    # When a multi-agent episode ends: "agent_0" (as highway-env: agent 0 crashed or
    # off-road-terminal), "any" or "all" controlled vehicles done.
    "multi_agent_termination": "agent_0",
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


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Static configuration: everything that sets a shape or Python control flow.

    Attributes:
        env_id: "highway-v0" or "highway-fast-v0".
        lanes_count: number of lanes (lane 0 at y = 0, lane k at y = 4k).
        vehicles_count: number of traffic (IDM) vehicles.
        controlled_vehicles: number of controlled (MDP) vehicles, K.
        simulation_frequency, policy_frequency: [Hz].
        traffic_check_collisions: False in highway-fast-v0 (traffic pairs never tested).
        multi_agent_action, multi_agent_observation: whether a leading agent axis is used.
        multi_agent_termination: "agent_0", "any" or "all".
        lateral, longitudinal: DiscreteMetaAction axes.
        num_target_speeds: length of the MDP `target_speeds` grid.
        obs_features: Kinematics feature names, in column order.
        obs_vehicles_count: rows of the Kinematics observation.
        features_range: ((name, lo, hi), ...) or None for highway-env's lazy default.
        absolute, normalize, clip, see_behind, observe_intentions: Kinematics options.
    """

    env_id: str
    lanes_count: int
    vehicles_count: int
    controlled_vehicles: int
    simulation_frequency: int
    policy_frequency: int
    traffic_check_collisions: bool
    multi_agent_action: bool
    multi_agent_observation: bool
    multi_agent_termination: str
    lateral: bool
    longitudinal: bool
    num_target_speeds: int
    obs_features: tuple[str, ...]
    obs_vehicles_count: int
    features_range: tuple[tuple[str, float, float], ...] | None
    absolute: bool
    normalize: bool
    clip: bool
    see_behind: bool
    observe_intentions: bool

    @property
    def num_vehicles(self) -> int:
        """Total vehicle slots N = controlled + traffic."""
        return self.controlled_vehicles + self.vehicles_count

    @property
    def n_frames(self) -> int:
        """Integration frames per env step (floor division, as highway-env)."""
        return int(self.simulation_frequency // self.policy_frequency)

    @property
    def dt(self) -> float:
        """Integration step [s]."""
        return 1 / self.simulation_frequency

    @property
    def num_actions(self) -> int:
        """Size of the DiscreteMetaAction space."""
        return 5 if (self.lateral and self.longitudinal) else 3

    @property
    def controlled_index(self) -> tuple[int, ...]:
        """Slot of each controlled vehicle in `road.vehicles` order (interleaved spawn)."""
        bins = near_split(self.vehicles_count, self.controlled_vehicles)
        starts = np.cumsum([0] + [b + 1 for b in bins[:-1]])
        return tuple(int(s) for s in starts)


@struct.dataclass
class IDMParams:
    """IDM constants (vehicle/behavior.py::IDMVehicle)."""

    acc_max: Array  # [m/s2] final clip of the IDM command
    comfort_acc_max: Array  # [m/s2]
    comfort_acc_min: Array  # [m/s2]
    distance_wanted: Array  # [m]
    time_wanted: Array  # [s]
    delta_range: Array  # (2,) range of the per-vehicle exponent drawn at reset


@struct.dataclass
class MOBILParams:
    """MOBIL lane-change constants (vehicle/behavior.py::IDMVehicle)."""

    politeness: Array  # in [0, 1]
    lane_change_min_acc_gain: Array  # [m/s2]
    lane_change_max_braking_imposed: Array  # [m/s2]
    lane_change_delay: Array  # [s]


@struct.dataclass
class EnvParams:
    """Dynamic parameters: change or vmap them without retracing.

    Attributes:
        duration: episode time limit [s].
        ego_spacing: spawn gap factor of controlled vehicles.
        vehicles_density: traffic density (spawn gap factor 1/density).
        initial_lane_id: spawn lane of controlled vehicles, -1 for uniform random.
        collision_reward, right_lane_reward, high_speed_reward, lane_change_reward:
            reward weights (lane_change_reward is unused, as in highway-env).
        reward_speed_range: (2,) forward speeds mapped to [0, 1] [m/s].
        normalize_reward: map the reward to [0, 1].
        offroad_terminal: terminate when the vehicle leaves the road.
        target_speeds: (num_target_speeds,) MDPVehicle speed grid [m/s].
        speed_limit: lane speed limit [m/s] (traffic spawn speeds, IDM target clip).
        idm, mobil: traffic behaviour constants.
        policy_frequency: [Hz], static (not a leaf): the env step period, for
            `max_steps_in_episode`.

    `replace` casts new values to the dtype of the field they replace (so
    `params.replace(duration=10.0)` does not retrace a jitted function) and refuses a
    vector field of another length (`target_speeds` must keep the config's grid size) or
    a concrete non-finite value. Leading batch axes (for `vmap`) are allowed.
    """

    duration: Array
    ego_spacing: Array
    vehicles_density: Array
    initial_lane_id: Array
    collision_reward: Array
    right_lane_reward: Array
    high_speed_reward: Array
    lane_change_reward: Array
    reward_speed_range: Array
    normalize_reward: Array
    offroad_terminal: Array
    target_speeds: Array
    speed_limit: Array
    idm: IDMParams
    mobil: MOBILParams
    policy_frequency: float = struct.field(pytree_node=False, default=1)

    @property
    def max_steps_in_episode(self) -> Array:
        """Env steps until the time limit truncates the episode, ceil(duration x
        policy_frequency) (int32; gymnax's name, read by gymnax clients)."""
        return jnp.ceil(self.duration * self.policy_frequency).astype(jnp.int32)


# Fields whose last axis is part of the value (its length is fixed by the config).
VECTOR_FIELDS = ("reward_speed_range", "target_speeds", "delta_range")


def _checked_replace(self, **updates):
    """`dataclasses.replace` with each new value cast to the dtype of the value it replaces
    (see `EnvParams`)."""
    cast = {}
    for name, value in updates.items():
        old = getattr(self, name)
        if name not in {f.name for f in dataclasses.fields(self)} or not hasattr(old, "dtype"):
            cast[name] = value  # nested params and static fields: as given
            continue
        new = jnp.asarray(value, old.dtype)
        if name in VECTOR_FIELDS and (new.ndim < 1 or new.shape[-1] != old.shape[-1]):
            raise ValueError(
                f"params.{name} must keep its last axis of length {old.shape[-1]} (set by the "
                f"config); got shape {new.shape}"
            )
        if not isinstance(new, jax.core.Tracer) and jnp.issubdtype(new.dtype, jnp.floating):
            if not np.all(np.isfinite(np.asarray(new))):
                raise ValueError(f"params.{name} must be finite; got {value!r}")
        cast[name] = new
    return dataclasses.replace(self, **cast)


for _cls in (IDMParams, MOBILParams, EnvParams):
    _cls.replace = _checked_replace


def multi_agent_config(controlled_vehicles: int = 3, vehicles_count: int = 10) -> dict:
    """highway-env config of K controlled vehicles with MultiAgentAction of
    DiscreteMetaAction and MultiAgentObservation of Kinematics (defaults: the 3 + 10 setup)."""
    return {
        "controlled_vehicles": controlled_vehicles,
        "vehicles_count": vehicles_count,
        "action": {"type": "MultiAgentAction", "action_config": {"type": "DiscreteMetaAction"}},
        "observation": {
            "type": "MultiAgentObservation",
            "observation_config": {"type": "Kinematics"},
        },
    }


def near_split(x: int, num_bins: int) -> list[int]:
    """Split `x` into `num_bins` near-equal bins, larger bins first.

    Source: highway_env/utils.py::near_split
    """
    quotient, remainder = divmod(x, num_bins)
    return [quotient + 1] * remainder + [quotient] * (num_bins - remainder)


def _check_keys(given: dict, allowed: dict, where: str) -> None:
    unknown = sorted(set(given) - set(allowed))
    if unknown:
        raise ValueError(f"unknown {where} key(s) {unknown}; allowed keys: {sorted(allowed)}")


def _resolve_observation(obs_cfg: dict) -> tuple[dict, bool]:
    obs_cfg = dict(obs_cfg)
    multi = obs_cfg.get("type") == "MultiAgentObservation"
    if multi:
        _check_keys(obs_cfg, {"type": 0, "observation_config": 0}, "observation")
        inner = dict(obs_cfg.get("observation_config", {"type": "Kinematics"}))
    else:
        inner = obs_cfg
    kind = inner.get("type")
    if kind != "Kinematics":
        raise NotImplementedError(
            f"observation type {kind!r} is not supported yet; supported: 'Kinematics' "
            "(optionally inside 'MultiAgentObservation')"
        )
    _check_keys(inner, KINEMATICS_DEFAULTS, "observation")
    resolved = {**copy.deepcopy(KINEMATICS_DEFAULTS), **inner}
    bad = [f for f in resolved["features"] if f not in KINEMATICS_FEATURES]
    if bad or not resolved["features"]:
        raise NotImplementedError(
            f"observation features {bad} are not supported; supported: {list(KINEMATICS_FEATURES)}"
        )
    count = resolved["vehicles_count"]
    if not isinstance(count, int) or count < 2:
        raise ValueError(
            f"observation vehicles_count={count!r} is not allowed; it must be an int "
            ">= 2 (highway-env returns a wrongly shaped observation for 1)"
        )
    if resolved["order"] != "sorted":
        raise NotImplementedError(
            f"observation order={resolved['order']!r} is not supported; supported: 'sorted'"
        )
    fr = resolved["features_range"]
    if fr is not None and (
        not isinstance(fr, dict) or any(len(v) != 2 or not v[1] > v[0] for v in fr.values())
    ):
        raise ValueError(
            "observation features_range must map feature names to [lo, hi] with "
            f"hi > lo; got {fr!r}"
        )
    if multi:
        return {"type": "MultiAgentObservation", "observation_config": resolved}, True
    return resolved, False


def _resolve_action(act_cfg: dict) -> tuple[dict, bool]:
    act_cfg = dict(act_cfg)
    multi = act_cfg.get("type") == "MultiAgentAction"
    if multi:
        _check_keys(act_cfg, {"type": 0, "action_config": 0}, "action")
        inner = dict(act_cfg.get("action_config", {"type": "DiscreteMetaAction"}))
    else:
        inner = act_cfg
    kind = inner.get("type")
    if kind != "DiscreteMetaAction":
        raise NotImplementedError(
            f"action type {kind!r} is not supported yet; supported: "
            "'DiscreteMetaAction' (optionally inside 'MultiAgentAction')"
        )
    _check_keys(inner, DISCRETE_META_DEFAULTS, "action")
    resolved = {**copy.deepcopy(DISCRETE_META_DEFAULTS), **inner}
    if not (resolved["lateral"] or resolved["longitudinal"]):
        raise ValueError("action: 'lateral' and 'longitudinal' cannot both be False")
    ts = np.asarray(resolved["target_speeds"], dtype=np.float64)
    if ts.ndim != 1 or ts.size < 2 or not np.all(np.diff(ts) > 0):
        raise ValueError(
            "action target_speeds must be an increasing list of >= 2 speeds (a uniform "
            f"grid, as MDPVehicle.speed_to_index assumes); got {resolved['target_speeds']}"
        )
    resolved["target_speeds"] = [float(v) for v in ts]
    if multi:
        return {"type": "MultiAgentAction", "action_config": resolved}, True
    return resolved, False


def _require(cond: bool, key: str, value: Any, allowed: str) -> None:
    if not cond:
        raise ValueError(f"config[{key!r}]={value!r} is not allowed; {allowed}")


def resolve_config(env_id: str, config: dict | None = None) -> dict:
    """Merge a highway-env style config over the env's defaults and validate it.

    Raises:
        ValueError: unknown env id or key, or a value out of its allowed range.
        NotImplementedError: a highway-env option jaxhighway does not support yet.
    """
    if env_id not in ENV_IDS:
        raise ValueError(f"unknown env id {env_id!r}; allowed: {list(ENV_IDS)}")
    defaults = {**copy.deepcopy(HIGHWAY_DEFAULTS), **EXTRA_DEFAULTS}
    if env_id == "highway-fast-v0":
        defaults.update(FAST_OVERRIDES)
    config = dict(config or {})
    _check_keys(config, defaults, "config")
    cfg = {**defaults, **copy.deepcopy(config)}
    cfg["observation"], _ = _resolve_observation(cfg["observation"])
    cfg["action"], _ = _resolve_action(cfg["action"])

    def is_int(v):
        return isinstance(v, int | np.integer) and not isinstance(v, bool)

    def is_num(v):
        return isinstance(v, int | float | np.number) and not isinstance(v, bool)

    _require(is_int(cfg["lanes_count"]) and cfg["lanes_count"] >= 1,
             "lanes_count", cfg["lanes_count"], "it must be an int >= 1")  # fmt: skip
    _require(is_int(cfg["vehicles_count"]) and cfg["vehicles_count"] >= 0,
             "vehicles_count", cfg["vehicles_count"], "it must be an int >= 0")  # fmt: skip
    _require(is_int(cfg["controlled_vehicles"]) and cfg["controlled_vehicles"] >= 1,
             "controlled_vehicles", cfg["controlled_vehicles"],
             "it must be an int >= 1")  # fmt: skip
    for key in ("simulation_frequency", "policy_frequency"):
        _require(is_num(cfg[key]) and cfg[key] > 0, key, cfg[key], "it must be > 0")
    _require(cfg["policy_frequency"] <= cfg["simulation_frequency"], "policy_frequency",
             cfg["policy_frequency"],
             f"it must be <= simulation_frequency ({cfg['simulation_frequency']})")  # fmt: skip
    _require(is_num(cfg["duration"]) and cfg["duration"] > 0, "duration",
             cfg["duration"], "it must be > 0 [s]")  # fmt: skip
    for key in ("ego_spacing", "vehicles_density"):
        _require(is_num(cfg[key]) and cfg[key] > 0, key, cfg[key], "it must be > 0")
    lane_id = cfg["initial_lane_id"]
    _require(lane_id is None or (is_int(lane_id) and 0 <= lane_id < cfg["lanes_count"]),
             "initial_lane_id", lane_id,
             f"it must be None or an int in [0, {cfg['lanes_count'] - 1}]")  # fmt: skip
    rsr = cfg["reward_speed_range"]
    _require(len(rsr) == 2 and rsr[1] != rsr[0], "reward_speed_range", rsr,
             "it must be [low, high] with high != low")  # fmt: skip
    _require(cfg["multi_agent_termination"] in TERMINATION_MODES,
             "multi_agent_termination", cfg["multi_agent_termination"],
             f"allowed: {list(TERMINATION_MODES)}")  # fmt: skip
    if cfg["other_vehicles_type"] != IDM_VEHICLE:
        raise NotImplementedError(
            f"other_vehicles_type {cfg['other_vehicles_type']!r} is not supported yet; "
            f"supported: {IDM_VEHICLE!r}"
        )
    if cfg["offscreen_rendering"] is None:  # highway-env: render_mode != "human"
        cfg["offscreen_rendering"] = True
    if cfg["manual_control"]:
        raise NotImplementedError("manual_control=True is not supported")
    return cfg


def build(env_id: str, cfg: dict) -> tuple[EnvConfig, EnvParams]:
    """Split a resolved config dict into the static `EnvConfig` and dynamic `EnvParams`."""
    obs = cfg["observation"]
    multi_obs = obs["type"] == "MultiAgentObservation"
    obs = obs["observation_config"] if multi_obs else obs
    act = cfg["action"]
    multi_act = act["type"] == "MultiAgentAction"
    act = act["action_config"] if multi_act else act
    fr = obs["features_range"]
    env_config = EnvConfig(
        env_id=env_id,
        lanes_count=int(cfg["lanes_count"]),
        vehicles_count=int(cfg["vehicles_count"]),
        controlled_vehicles=int(cfg["controlled_vehicles"]),
        simulation_frequency=cfg["simulation_frequency"],
        policy_frequency=cfg["policy_frequency"],
        traffic_check_collisions=env_id != "highway-fast-v0",
        multi_agent_action=multi_act,
        multi_agent_observation=multi_obs,
        multi_agent_termination=cfg["multi_agent_termination"],
        lateral=bool(act["lateral"]),
        longitudinal=bool(act["longitudinal"]),
        num_target_speeds=len(act["target_speeds"]),
        obs_features=tuple(obs["features"]),
        obs_vehicles_count=int(obs["vehicles_count"]),
        features_range=None
        if fr is None
        else tuple((k, float(v[0]), float(v[1])) for k, v in fr.items()),
        absolute=bool(obs["absolute"]),
        normalize=bool(obs["normalize"]),
        clip=bool(obs["clip"]),
        see_behind=bool(obs["see_behind"]),
        observe_intentions=bool(obs["observe_intentions"]),
    )
    f = float_dtype()

    def scalar(v):
        return jnp.asarray(v, f)

    lane_id = cfg["initial_lane_id"]
    params = EnvParams(
        duration=scalar(cfg["duration"]),
        ego_spacing=scalar(cfg["ego_spacing"]),
        vehicles_density=scalar(cfg["vehicles_density"]),
        initial_lane_id=jnp.asarray(-1 if lane_id is None else lane_id, jnp.int32),
        collision_reward=scalar(cfg["collision_reward"]),
        right_lane_reward=scalar(cfg["right_lane_reward"]),
        high_speed_reward=scalar(cfg["high_speed_reward"]),
        lane_change_reward=scalar(cfg["lane_change_reward"]),
        reward_speed_range=jnp.asarray(cfg["reward_speed_range"], f),
        normalize_reward=jnp.asarray(bool(cfg["normalize_reward"])),
        offroad_terminal=jnp.asarray(bool(cfg["offroad_terminal"])),
        target_speeds=jnp.asarray(act["target_speeds"], f),
        speed_limit=scalar(30.0),
        idm=IDMParams(
            acc_max=scalar(6.0),
            comfort_acc_max=scalar(3.0),
            comfort_acc_min=scalar(-5.0),
            distance_wanted=scalar(10.0),
            time_wanted=scalar(1.5),
            delta_range=jnp.asarray([3.5, 4.5], f),
        ),
        mobil=MOBILParams(
            politeness=scalar(0.0),
            lane_change_min_acc_gain=scalar(0.2),
            lane_change_max_braking_imposed=scalar(2.0),
            lane_change_delay=scalar(1.0),
        ),
        policy_frequency=cfg["policy_frequency"],
    )
    return env_config, params
