"""A resolved highway-env config dict (`jaxhighway.config.resolve_config`) split into the
static `EnvConfig` and the dynamic `EnvParams` (`jaxhighway.params`): the highway's
`build`, and the pieces every road-network scenario's `build` shares.
"""

import jax.numpy as jnp

from jaxhighway.action_config import DISCRETE_META_DEFAULTS
from jaxhighway.behaviors import BehaviorParams, behavior_params, mixed_traffic, mixture_of
from jaxhighway.observation_config import KINEMATICS_DEFAULTS, grayscale_config
from jaxhighway.params import (
    EnvConfig,
    EnvParams,
    OccupancyGridConfig,
    idm_defaults,
    mobil_defaults,
)
from jaxhighway.time_to_collision import time_bins
from jaxhighway.utils import float_dtype


def network_env_config(
    env_id: str, cfg: dict, lanes_count: int, vehicles_count: int, **fields
) -> EnvConfig:
    """The `EnvConfig` of a road-network scenario: its K = `controlled_vehicles` agents
    first (slots 0..K-1), every vehicle checking collisions, the observation and action
    fields of `cfg`; `lanes_count` is the agents' first road's (the default Kinematics y
    range); `fields`: further `EnvConfig` fields."""
    k = int(cfg["controlled_vehicles"])
    return EnvConfig(
        env_id=env_id,
        lanes_count=lanes_count,
        vehicles_count=vehicles_count,
        controlled_vehicles=k,
        simulation_frequency=cfg["simulation_frequency"],
        policy_frequency=cfg["policy_frequency"],
        traffic_check_collisions=True,
        controlled_slots=tuple(range(k)),
        mixed_traffic=mixed_traffic(cfg),
        **fields,
        **interface_fields(cfg),
    )


def interface_fields(cfg: dict) -> dict:
    """`EnvConfig` fields of the observation and action types of a resolved config."""
    obs = cfg["observation"]
    multi_obs = obs["type"] == "MultiAgentObservation"
    obs = obs["observation_config"] if multi_obs else obs
    act = cfg["action"]
    multi_act = act["type"] == "MultiAgentAction"
    act = act["action_config"] if multi_act else act
    typed = ("TimeToCollision", "OccupancyGrid", "LidarObservation", "GrayscaleObservation")
    obs_type = obs["type"] if obs["type"] in typed else "Kinematics"
    grayscale = grayscale_config(obs, cfg) if obs_type == "GrayscaleObservation" else None
    ttc_bins = 0
    grid = None
    if obs_type == "TimeToCollision":
        ttc_bins = time_bins(obs["horizon"], cfg["policy_frequency"])
    if obs_type == "OccupancyGrid":
        grid = occupancy_grid_config(obs)
    lidar = {}
    if obs_type == "LidarObservation":
        lidar = dict(lidar_cells=int(obs["cells"]), lidar_range=float(obs["maximum_range"]),
                     lidar_normalize=bool(obs["normalize"]))  # fmt: skip
    if obs_type != "Kinematics":
        obs = KINEMATICS_DEFAULTS
    fr = obs["features_range"]
    if act["type"] == "DiscreteMetaAction":
        action = {"num_target_speeds": len(act["target_speeds"])}
    else:
        speed_range = act["speed_range"]
        action = {
            "num_target_speeds": len(DISCRETE_META_DEFAULTS["target_speeds"]),
            "action_type": act["type"],
            "acceleration_range": tuple(act["acceleration_range"]),
            "steering_range": tuple(act["steering_range"]),
            "speed_range": None if speed_range is None else tuple(speed_range),
            "action_clip": bool(act["clip"]),
            "actions_per_axis": int(act.get("actions_per_axis", 3)),
            "dynamical": bool(act["dynamical"]),
        }
    return dict(
        obs_type=obs_type,
        ttc_bins=ttc_bins,
        occupancy_grid=grid,
        grayscale=grayscale,
        **lidar,
        multi_agent_action=multi_act,
        multi_agent_observation=multi_obs,
        multi_agent_termination=cfg["multi_agent_termination"],
        lateral=bool(act["lateral"]),
        longitudinal=bool(act["longitudinal"]),
        **action,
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
        include_obstacles=bool(obs["include_obstacles"]),
    )


def occupancy_grid_config(obs: dict) -> OccupancyGridConfig:
    """The static options of a resolved OccupancyGrid observation config."""
    return OccupancyGridConfig(
        features=tuple(obs["features"]),
        grid_size=tuple((float(lo), float(hi)) for lo, hi in obs["grid_size"]),
        grid_step=tuple(float(v) for v in obs["grid_step"]),
        features_range=tuple(
            (k, float(v[0]), float(v[1])) for k, v in obs["features_range"].items()
        ),
        align_to_vehicle_axes=bool(obs["align_to_vehicle_axes"]),
        clip=bool(obs["clip"]),
        as_image=bool(obs["as_image"]),
    )


def action_config(cfg: dict) -> dict:
    """The (inner) action config of a resolved config."""
    act = cfg["action"]
    return act["action_config"] if act["type"] == "MultiAgentAction" else act


def target_speeds(act: dict) -> list[float]:
    """The MDP speed grid of an (inner) action config: its own, or MDPVehicle's default
    where the controlled vehicles are not MDP vehicles (TimeToCollision still reads it)."""
    return act.get("target_speeds", DISCRETE_META_DEFAULTS["target_speeds"])


def build(env_id: str, cfg: dict) -> tuple[EnvConfig, EnvParams]:
    """Split a resolved highway config dict into the static `EnvConfig` and dynamic
    `EnvParams`."""
    act = action_config(cfg)
    env_config = EnvConfig(
        env_id=env_id,
        lanes_count=int(cfg["lanes_count"]),
        vehicles_count=int(cfg["vehicles_count"]),
        controlled_vehicles=int(cfg["controlled_vehicles"]),
        simulation_frequency=cfg["simulation_frequency"],
        policy_frequency=cfg["policy_frequency"],
        traffic_check_collisions=env_id != "highway-fast-v0",
        mixed_traffic=mixed_traffic(cfg),
        **interface_fields(cfg),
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
        target_speeds=jnp.asarray(target_speeds(act), f),
        speed_limit=scalar(30.0),
        idm=idm_defaults(),
        mobil=mobil_defaults(),
        policy_frequency=cfg["policy_frequency"],
        behavior=traffic_behavior_params(cfg),
    )
    return env_config, params


def traffic_behavior_params(cfg: dict) -> BehaviorParams | None:
    """`EnvParams.behavior` / `NetworkParams.behavior` of a resolved config: the class
    mixture and whether linear parameters are drawn, None for IDM-only traffic."""
    if not mixed_traffic(cfg):
        return None
    return behavior_params(mixture_of(cfg), cfg["randomize_behavior"] is not False)


def network_params_fields(cfg: dict) -> dict:
    """The `NetworkParams` fields every road-network scenario takes alike from a resolved
    config: the MDP speed grid, IDMVehicle's and MOBIL's class constants, the traffic's
    behaviour rows and the policy frequency."""
    return dict(
        target_speeds=jnp.asarray(target_speeds(action_config(cfg)), float_dtype()),
        idm=idm_defaults(),
        mobil=mobil_defaults(),
        behavior=traffic_behavior_params(cfg),
        policy_frequency=cfg["policy_frequency"],
    )
