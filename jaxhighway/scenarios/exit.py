"""exit-v0 and exit-v1: a highway with an exit lane and a ramp. Port of
highway_env/envs/exit_env.py::ExitEnv (a HighwayEnv) and its ConnectedLane variant
(highway-env 1.12.1).

Road: `lanes_count` (6) straight lanes from x = 0 to 400 ("0" -> "1"), one more (the exit
lane, y = 4 lanes_count) from 400 to 500 ("1" -> "2"), `lanes_count` again to 1000
("2" -> "3"), lane k's speed limit 26 - 3.4 k; the ramp ("2" -> "exit") is a forbidden
quarter circle of radius 150 m from the end of the exit lane.

Vehicles, in `road.vehicles` order, each placed ahead of every vehicle placed before
(`Vehicle.create_random`: s = the largest s so far, 3 offsets for the first, plus offset
U(0.9, 1.1), offset = spacing (12 + speed) exp(-5 lanes_count / 40)): the
`controlled_vehicles` MDP vehicles on lane ("0", "1", 0) at 25 m/s with spacing
`ego_spacing`, then `vehicles_count` IDM vehicles on lane k ~ P(k) = k / sum(k) at its
speed limit with spacing 1 / `vehicles_density`, routed to "3", never changing lane.

Reward (per controlled vehicle): `collision_reward` crashed + `goal_reward` success +
`high_speed_reward` clip(lmap(v, `reward_speed_range`, [0, 1]), 0, 1) +
`right_lane_reward` target lane id, mapped from [collision, goal] to [0, 1] and clipped
with `normalize_reward`; success: the target lane is the exit lane or the ramp.
Terminated: crashed (or off road with `offroad_terminal`). Truncated: `duration`.
Observation: ExitObservation (Kinematics with the observer's x replaced by its s on the
exit lane) of 15 vehicles, or Kinematics.
"""

import copy

import jax
import jax.numpy as jnp
import numpy as np

from jaxhighway.action_config import VEHICLE_ACTION_TYPES
from jaxhighway.config import EXTRA_DEFAULTS, _fail, _int, _real, highway_defaults
from jaxhighway.config_params import network_env_config, network_params_fields
from jaxhighway.network import DEFAULT_WIDTH, CircularLane, RoadNetwork, straight_road_network
from jaxhighway.network_neighbours import Obstacles
from jaxhighway.observation_config import NETWORK_OBSERVATION_TYPES
from jaxhighway.rewards import weighted_sum
from jaxhighway.routes import route_table
from jaxhighway.scenarios.placement import class_traffic_rows, place_vehicles, traffic_behaviors
from jaxhighway.types import Vehicles
from jaxhighway.utils import float_dtype, lmap

EXIT_DEFAULTS = {
    "observation": {
        "type": "ExitObservation",
        "vehicles_count": 15,
        "features": ["presence", "x", "y", "vx", "vy", "cos_h", "sin_h"],
        "clip": False,
    },
    "action": {"type": "DiscreteMetaAction", "target_speeds": [18, 24, 30]},
    "lanes_count": 6,
    "collision_reward": 0,
    "high_speed_reward": 0.1,
    "right_lane_reward": 0,
    "normalize_reward": True,
    "goal_reward": 1,
    "vehicles_count": 20,
    "vehicles_density": 1.5,
    "controlled_vehicles": 1,
    "duration": 18,
    "simulation_frequency": 5,
    "scaling": 5,
}
REWARD_TERMS = ("collision_reward", "goal_reward", "high_speed_reward", "right_lane_reward")
ROAD_LENGTH, EXIT_POSITION, EXIT_LENGTH, RAMP_RADIUS = 1000.0, 400.0, 100.0, 150.0
EGO_SPEED = 25.0
DESTINATION = "3"
MAX_LANES = 64


def make_road(lanes_count: int) -> RoadNetwork:
    """Source: highway_env/envs/exit_env.py::ExitEnv._create_road"""
    net = straight_road_network(lanes_count, start=0, length=EXIT_POSITION, nodes_str=("0", "1"))
    net = straight_road_network(lanes_count + 1, start=EXIT_POSITION, length=EXIT_LENGTH,
                                nodes_str=("1", "2"), net=net)  # fmt: skip
    net = straight_road_network(lanes_count, start=EXIT_POSITION + EXIT_LENGTH,
                                length=ROAD_LENGTH - EXIT_POSITION - EXIT_LENGTH,
                                nodes_str=("2", "3"), net=net)  # fmt: skip
    for tos in net.graph.values():
        for lanes in tos.values():
            for i, lane in enumerate(lanes):
                lane.speed_limit = 26 - 3.4 * i
    start = np.array([EXIT_POSITION + EXIT_LENGTH, lanes_count * DEFAULT_WIDTH])
    center = start + np.array([0, RAMP_RADIUS])
    net.add_lane("2", "exit", CircularLane(center, RAMP_RADIUS, 3 * np.pi / 2, 2 * np.pi,
                                           forbidden=True))  # fmt: skip
    return net


def spawn_offset(spacing, speed, lanes_count: int):
    """`create_random`'s offset [m] before its U(0.9, 1.1) factor."""
    return spacing * (12 + 1.0 * speed) * np.exp(-5 / 40 * lanes_count)


class ExitScenario:
    randomized_traffic = False  # highway-env keeps the class constants
    name = "exit"
    ids = ("exit-v0", "exit-v1")
    observation_types = ("ExitObservation", *NETWORK_OBSERVATION_TYPES)
    action_types = VEHICLE_ACTION_TYPES

    def default_config(self, env_id: str) -> dict:
        cfg = highway_defaults("highway-v0")
        cfg.update(copy.deepcopy(EXIT_DEFAULTS))
        cfg["neighbour_vehicles_connected_lanes"] = env_id == "exit-v1"
        cfg.update(EXTRA_DEFAULTS)
        return cfg

    def validate(self, cfg: dict) -> None:
        _int(cfg, "lanes_count", 2, MAX_LANES)
        _int(cfg, "controlled_vehicles", 1, 64)
        for key in ("duration", "ego_spacing", "vehicles_density"):
            _real(cfg, key, positive=True)
        if cfg["normalize_reward"] and cfg["collision_reward"] == cfg["goal_reward"]:
            _fail("config", "collision_reward", cfg["collision_reward"],
                  "with normalize_reward it must differ from goal_reward (the normalisation "
                  "divides by their difference)")  # fmt: skip

    def build(self, env_id: str, cfg: dict, checked: bool, bit_exact: bool):
        from jaxhighway.network_env import NetworkEnv, NetworkParams

        lanes_count = int(cfg["lanes_count"])
        net = make_road(lanes_count)
        spec = net.spec()
        obs = cfg["observation"]
        exit_observation = obs.get("observation_config", obs)["type"] == "ExitObservation"
        # The observers' first road sets the observation's default y range.
        exit_lane = spec.lane_id(("1", "2", lanes_count)) if exit_observation else -1
        env_config = network_env_config(env_id, cfg, lanes_count, int(cfg["vehicles_count"]),
                                        observer_x_lane=exit_lane)  # fmt: skip
        f = float_dtype()

        def scalar(v):
            return jnp.asarray(v, f)

        params = NetworkParams(
            lanes=net.table(f),
            obstacles=Obstacles.none(f),
            reward_weights={name: scalar(cfg.get(name, 0)) for name in REWARD_TERMS},
            reward_speed_range=jnp.asarray(cfg["reward_speed_range"], f),
            normalize_reward=jnp.asarray(bool(cfg["normalize_reward"])),
            duration=scalar(cfg["duration"]),
            spawn={
                "ego_spacing": scalar(cfg["ego_spacing"]),
                "vehicles_density": scalar(cfg["vehicles_density"]),
                "delta": scalar(4.0),  # IDMVehicle.DELTA (exit-v0 does not randomise it)
            },
            **network_params_fields(cfg),
        )
        env = NetworkEnv(self, env_config, cfg, spec, checked, bit_exact,
                         route_table(spec, (DESTINATION,)), traffic_lane_changes=False)  # fmt: skip
        env.offroad_terminal = bool(cfg["offroad_terminal"])
        return env, params

    # ----------------------------------------------------------------- AbstractEnv hooks
    def spawn(self, key, params, env) -> Vehicles:
        """Sample highway-env's spawn distribution (`ExitEnv._create_vehicles`)."""
        f = float_dtype()
        c = env.env_config
        k, m, lanes_count = env.num_agents, c.vehicles_count, c.lanes_count
        key_lane, key_u = jax.random.split(key)
        ids = jnp.arange(lanes_count)
        lane = jax.random.choice(key_lane, lanes_count, (m,), p=ids / ids.sum())
        u = jax.random.uniform(key_u, (k + m,), f, 0.9, 1.1)
        offset = self.offsets(env, params, lane)
        # Each vehicle goes ahead of every vehicle before it (on parallel lanes from x = 0,
        # where s is x), in order: s_i = s_(i-1) + offset_i u_i, from 3 offset_0.
        first = 3 * offset[0] + offset[0] * u[0]

        def place(previous, step):
            s = previous + step[0] * step[1]
            return s, s

        _, rest = jax.lax.scan(place, first, (offset[1:], u[1:]))
        s = jnp.concatenate([first[None], rest])
        return self.vehicles(env, params, lane, s, traffic_behaviors(key, env, params))

    def seed_draws(self, env, params, seed: int) -> tuple:
        """`vehicles`'s draws (after params) of highway-env's `reset(seed=seed)`, replayed on
        the host (`uniform(0.9, 1.1)` for each controlled vehicle, then for each traffic
        vehicle its lane's `choice(lanes, p=lanes / sum)` and `uniform(0.9, 1.1)`), and
        the positions accumulated there as highway-env does."""
        rng = np.random.Generator(np.random.PCG64(seed))
        c = env.env_config
        lanes = np.arange(c.lanes_count)
        u = [rng.uniform(0.9, 1.1) for _ in range(env.num_agents)]
        lane = []
        for _ in range(c.vehicles_count):
            lane.append(int(rng.choice(lanes, size=1, p=lanes / lanes.sum()).astype(int)[0]))
            u.append(rng.uniform(0.9, 1.1))
        lane = jnp.asarray(lane, jnp.int32)
        offset = np.asarray(self.offsets(env, params, lane), np.float64)
        s, x = [], None
        for offset_i, u_i in zip(offset, u, strict=True):
            x = (3 * offset_i if x is None else x) + offset_i * u_i
            s.append(x)
        return (lane, jnp.asarray(np.array(s), float_dtype()), class_traffic_rows(env, params))

    def offsets(self, env, params, traffic_lane) -> jax.Array:
        """`create_random`'s offset of every vehicle, controlled first (K + M,) [m]."""
        k = env.num_agents
        speed, _ = self._speeds(env, params, traffic_lane)
        n = speed.shape[0]
        spacing = jnp.where(jnp.arange(n) < k, params.spawn["ego_spacing"],
                            1 / params.spawn["vehicles_density"])  # fmt: skip
        return spawn_offset(spacing, speed, env.env_config.lanes_count).astype(speed.dtype)

    def _speeds(self, env, params, traffic_lane):
        """(speeds (K + M,) [m/s], spawn lane ids): 25 m/s on lane ("0", "1", 0) for the
        controlled vehicles, each traffic lane's speed limit."""
        k, lanes_count = env.num_agents, env.env_config.lanes_count
        first = jnp.asarray([env.spec.lane_id(("0", "1", i)) for i in range(lanes_count)])
        spawn_lane = jnp.concatenate([jnp.full(k, first[0]), first[traffic_lane]]).astype(jnp.int32)
        limit = params.lanes.speed_limit[spawn_lane]
        speed = jnp.where(jnp.arange(spawn_lane.shape[0]) < k, EGO_SPEED, limit)
        return speed.astype(float_dtype()), spawn_lane

    def vehicles(self, env, params, traffic_lane, s, behavior=None) -> Vehicles:
        """The vehicles of an episode from the traffic's lane ids (M,), every vehicle's
        s on its lane (K + M,) [m], controlled first, and every slot's traffic model
        (None: IDM only)."""
        speed, spawn_lane = self._speeds(env, params, traffic_lane)
        heading = jnp.zeros_like(s)
        delta = jnp.broadcast_to(params.spawn["delta"], s.shape)
        # The traffic plans its route to "3"; the controlled vehicles have none.
        destination = jnp.where(jnp.arange(s.shape[0]) < env.num_agents, -1, 0)
        return place_vehicles(env, params, spawn_lane, s, speed, heading, speed, delta,
                              destination.astype(jnp.int32), behavior=behavior)  # fmt: skip

    def rewards(self, env, v: Vehicles, action_ids, params) -> dict:
        """highway-env's reward terms about each controlled vehicle, (K,) each.

        Source: highway_env/envs/exit_env.py::ExitEnv._rewards
        """
        controlled = env.controlled
        dtype = v.speed.dtype
        target = self._reward_lane(env, v)
        lo, hi = params.reward_speed_range[0], params.reward_speed_range[1]
        local = jnp.asarray([i for _, _, i in env.spec.names], dtype)
        return {
            "collision_reward": v.crashed[controlled].astype(dtype),
            "goal_reward": self.success(env, v).astype(dtype),
            "high_speed_reward": jnp.clip(lmap(v.speed[controlled], (lo, hi), (0, 1)), 0, 1),
            "right_lane_reward": local[target],
        }

    def reward(self, components: dict, params) -> jax.Array:
        """Source: highway_env/envs/exit_env.py::ExitEnv._reward"""
        w = params.reward_weights
        total = weighted_sum(w, components, REWARD_TERMS)
        low, high = w["collision_reward"], w["goal_reward"]
        normalized = jnp.clip(lmap(total, (low, high), (0, 1)), 0, 1)
        return jnp.where(params.normalize_reward, normalized, total)

    def _reward_lane(self, env, v: Vehicles) -> jax.Array:
        """(K,) the lane the reward and success read: the target lane of a
        ControlledVehicle, the current lane of a plain (kinematic) Vehicle."""
        if env.env_config.continuous_action:
            return v.lane_index[env.controlled]
        return v.target_lane_index[env.controlled]

    def success(self, env, v: Vehicles) -> jax.Array:
        """Whether each controlled vehicle's (target) lane is the exit lane or the ramp.

        Source: highway_env/envs/exit_env.py::ExitEnv._is_success
        """
        lanes_count = env.env_config.lanes_count
        goals = jnp.asarray([env.spec.lane_id(("1", "2", lanes_count)),
                             env.spec.lane_id(("2", "exit", 0))])  # fmt: skip
        return jnp.any(self._reward_lane(env, v)[:, None] == goals, axis=-1)

    def info(self, env, v: Vehicles, params) -> dict:
        return {"is_success": self.success(env, v)}

    def terminated(self, env, v: Vehicles, params) -> jax.Array:
        """Source: highway_env/envs/highway_env.py::HighwayEnv._is_terminated"""
        from jaxhighway.network_env import is_on_road

        controlled = env.controlled
        crashed = v.crashed[controlled]
        if not env.offroad_terminal:
            return crashed
        return crashed | ~is_on_road(
            params.lanes, v.position[controlled], v.lane_index[controlled], env.bit_exact
        )


EXIT = ExitScenario()
