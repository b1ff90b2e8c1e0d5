"""u-turn-v0 and u-turn-v1: overtaking slow traffic through a two-lane U-turn. Port of
highway_env/envs/u_turn_env.py::UTurnEnv and ConnectedLaneUTurnEnv (highway-env 1.12.1).

Road (128 m straights, turn radius 20 m): two lanes "a" -> "b" (y = 44 and 48, along +x),
two counter-clockwise half circles "b" -> "c" round (128, 24) of radius 20 and 24, two
lanes "c" -> "d" back along -x (y = 4 and 0). Every lane's speed limit is 20 m/s.

Vehicles, in `road.vehicles` order: the ego (an MDPVehicle at (0, 44), 16 m/s, heading 0,
speeds [8, 16, 24], route to "d"); six IDM vehicles (`make_on_lane`: the lane's heading at
their s; route to "d") on ("a", "b", 0), ("a", "b", 1), ("b", "c", 1), ("b", "c", 0),
("c", "d", 0), ("c", "d", 1) at s = 25, 56, 0.5, 17.5, 1, 30 (+ 2 N) m and speed 13.5,
14.5, 4.5, 5.5, 3.5, 5.5 (+ 2 N) m/s (N: a standard normal, s then speed per vehicle);
only the first draws its IDM exponent (`randomize_behavior`, right after its speed).

Reward (per controlled vehicle): `collision_reward` crashed + `left_lane_reward` lane id
/ max(lanes - 1, 1) + `high_speed_reward` clip(lmap(v, `reward_speed_range`, [0, 1]), 0,
1), mapped from [collision, high speed + left lane] to [0, 1] with `normalize_reward`,
times on_road. Terminated: crashed. Truncated: `duration` (10 s).

Multi-agent (jaxhighway's extension, highway-env has none): `controlled_vehicles` K <= 2,
the second beside the ego at the start of ("a", "b", 1), also routed to "d".
"""

import copy

import jax
import jax.numpy as jnp
import numpy as np

from jaxhighway.action_config import VEHICLE_ACTION_TYPES
from jaxhighway.config import EXTRA_DEFAULTS, HIGHWAY_DEFAULTS, _fail, _int, _real
from jaxhighway.config_params import network_env_config, network_params_fields
from jaxhighway.lanes import heading_at
from jaxhighway.network import (
    CONTINUOUS,
    CONTINUOUS_LINE,
    DEFAULT_WIDTH,
    NONE,
    STRIPED,
    CircularLane,
    RoadNetwork,
    StraightLane,
)
from jaxhighway.network_neighbours import Obstacles
from jaxhighway.observation_config import NETWORK_OBSERVATION_TYPES
from jaxhighway.rewards import weighted_sum
from jaxhighway.routes import route_table
from jaxhighway.scenarios.merge import ABSTRACT_KEYS
from jaxhighway.scenarios.placement import TrafficRows, place_vehicles, traffic_behaviors
from jaxhighway.types import Vehicles
from jaxhighway.utils import float_dtype, lmap

U_TURN_DEFAULTS = {
    "observation": {"type": "TimeToCollision", "horizon": 16},
    "action": {"type": "DiscreteMetaAction", "target_speeds": [8, 16, 24]},
    "screen_width": 789,
    "screen_height": 289,
    "duration": 10,
    "collision_reward": -1.0,
    "left_lane_reward": 0.1,
    "high_speed_reward": 0.4,
    "reward_speed_range": [8, 24],
    "normalize_reward": True,
    "offroad_terminal": False,
}
REWARD_TERMS = ("collision_reward", "left_lane_reward", "high_speed_reward", "on_road_reward")
LENGTH, RADIUS = 128.0, 20.0
DESTINATION = "d"
POSITION_DEVIATION = SPEED_DEVIATION = 2.0
IDM_DELTA = 4.0  # IDMVehicle.DELTA of the traffic not randomised
# (lane, s [m], speed [m/s]) of each traffic vehicle, in road.vehicles order; the first
# draws its exponent.
TRAFFIC = ((("a", "b", 0), 25.0, 13.5), (("a", "b", 1), 56.0, 14.5),
           (("b", "c", 1), 0.5, 4.5), (("b", "c", 0), 17.5, 5.5),
           (("c", "d", 0), 1.0, 3.5), (("c", "d", 1), 30.0, 5.5))  # fmt: skip
# Which traffic vehicles highway-env calls `randomize_behavior` on: the first only.
RANDOMIZED = (True, False, False, False, False, False)
# Controlled vehicle k: (spawn lane, s [m]); the first is highway-env's ego.
AGENT_SPOTS = ((("a", "b", 0), 0.0), (("a", "b", 1), 0.0))
AGENT_SPEED = 16.0


def make_road(length: float = LENGTH) -> RoadNetwork:
    """Source: highway_env/envs/u_turn_env.py::UTurnEnv._make_road"""
    net = RoadNetwork()
    w = DEFAULT_WIDTH
    net.add_lane("c", "d", StraightLane([length, w], [0, w], line_types=(CONTINUOUS_LINE, STRIPED)))
    net.add_lane("c", "d", StraightLane([length, 0], [0, 0], line_types=(NONE, CONTINUOUS_LINE)))
    center = [length, w + RADIUS]
    radii = [RADIUS, RADIUS + w]
    line = [[CONTINUOUS, STRIPED], [NONE, CONTINUOUS]]
    for lane in [0, 1]:
        net.add_lane("b", "c", CircularLane(center, radii[lane], np.deg2rad(90), np.deg2rad(-90),
                                            clockwise=False, line_types=line[lane]))  # fmt: skip
    offset = 2 * RADIUS
    y = (2 * w + offset) - w
    net.add_lane("a", "b", StraightLane([0, y], [length, y], line_types=(CONTINUOUS_LINE, STRIPED)))
    y = 2 * w + offset
    net.add_lane("a", "b", StraightLane([0, y], [length, y], line_types=(NONE, CONTINUOUS_LINE)))
    return net


class UTurnScenario:
    randomized_traffic = RANDOMIZED
    name = "u-turn"
    ids = ("u-turn-v0", "u-turn-v1")
    observation_types = NETWORK_OBSERVATION_TYPES
    action_types = VEHICLE_ACTION_TYPES
    MAX_AGENTS = len(AGENT_SPOTS)
    destinations = (DESTINATION,)

    def default_config(self, env_id: str) -> dict:
        cfg = {k: copy.deepcopy(HIGHWAY_DEFAULTS[k]) for k in ABSTRACT_KEYS}
        cfg.update(copy.deepcopy(U_TURN_DEFAULTS))
        cfg["neighbour_vehicles_connected_lanes"] = env_id == "u-turn-v1"
        cfg.update(EXTRA_DEFAULTS)
        cfg["controlled_vehicles"] = 1  # jaxhighway's multi-agent U-turn
        return cfg

    def validate(self, cfg: dict) -> None:
        _int(cfg, "controlled_vehicles", 1, self.MAX_AGENTS)
        _real(cfg, "duration", positive=True)
        low = cfg["collision_reward"]
        if cfg["normalize_reward"] and low == cfg["high_speed_reward"] + cfg["left_lane_reward"]:
            _fail("config", "collision_reward", low,
                  "with normalize_reward it must differ from high_speed_reward + "
                  "left_lane_reward (the normalisation divides by their difference)")  # fmt: skip
        speed_range = cfg["reward_speed_range"]
        if len(speed_range) != 2 or speed_range[0] == speed_range[1]:
            _fail("config", "reward_speed_range", speed_range,
                  "it must be [low, high] with low != high (lmap divides by their "
                  "difference)")  # fmt: skip

    def build(self, env_id: str, cfg: dict, checked: bool, bit_exact: bool):
        from jaxhighway.network_env import NetworkEnv, NetworkParams

        net = make_road()
        spec = net.spec()
        env_config = network_env_config(env_id, cfg, len(net.graph["a"]["b"]), len(TRAFFIC))
        f = float_dtype()
        params = NetworkParams(
            lanes=net.table(f),
            obstacles=Obstacles.none(f),
            reward_weights={name: jnp.asarray(cfg.get(name, 0), f) for name in REWARD_TERMS},
            reward_speed_range=jnp.asarray(cfg["reward_speed_range"], f),
            normalize_reward=jnp.asarray(bool(cfg["normalize_reward"])),
            duration=jnp.asarray(cfg["duration"], f),
            spawn={"delta": jnp.asarray(IDM_DELTA, f)},
            **network_params_fields(cfg),
        )
        routes = route_table(spec, self.destinations)
        env = NetworkEnv(self, env_config, cfg, spec, checked, bit_exact, routes)
        return env, params

    # ----------------------------------------------------------------- AbstractEnv hooks
    def spawn(self, key, params, env) -> Vehicles:
        """Sample highway-env's spawn distribution (`UTurnEnv._make_vehicles`)."""
        f = float_dtype()
        key_normal, key_delta = jax.random.split(key)
        normal = jax.random.normal(key_normal, (len(TRAFFIC), 2), f)
        lo, hi = params.idm.delta_range[0], params.idm.delta_range[1]
        delta = jax.random.uniform(key_delta, (), f, lo, hi)
        behavior = traffic_behaviors(key, env, params)
        return self.vehicles(env, params, normal[:, 0], normal[:, 1], delta, behavior)

    def seed_draws(self, env, params, seed: int) -> tuple:
        """`vehicles`'s draws (after params) of highway-env's `reset(seed=seed)`, replayed on
        the host (`normal()` for s, then for the speed, per traffic vehicle in order; the
        first vehicle's `randomize_behavior` right after its speed: a LinearVehicle's 3 + 2
        `uniform`, then the `uniform` exponent)."""
        rng = np.random.Generator(np.random.PCG64(seed))
        lo, hi = (float(x) for x in np.asarray(params.idm.delta_range))
        s_noise, speed_noise, delta = [], [], None
        behaviors = TrafficRows(env, params)
        for i in range(len(TRAFFIC)):
            s_noise.append(rng.normal())
            speed_noise.append(rng.normal())
            behaviors.add(rng if RANDOMIZED[i] else None)
            if RANDOMIZED[i]:
                delta = rng.uniform(low=lo, high=hi)
        f = float_dtype()
        return (jnp.asarray(np.array(s_noise), f),
            jnp.asarray(np.array(speed_noise), f), jnp.asarray(delta, f), behaviors.stacked(),
        )  # fmt: skip

    def vehicles(self, env, params, s_noise, speed_noise, delta, behavior=None) -> Vehicles:
        """The vehicles of an episode from the traffic's standard-normal draws for s and
        speed (6,) each, the first traffic vehicle's exponent () and every slot's traffic
        model (None: IDM only)."""
        f = float_dtype()
        spec, k = env.spec, env.num_agents
        agents = AGENT_SPOTS[:k]
        spawn = [lane for lane, _ in agents] + [lane for lane, *_ in TRAFFIC]
        spawn_lane = jnp.asarray([spec.lane_id(lane) for lane in spawn], jnp.int32)
        traffic_s = jnp.asarray([s for _, s, _ in TRAFFIC], f) + s_noise * POSITION_DEVIATION
        traffic_speed = jnp.asarray([v for *_, v in TRAFFIC], f) + speed_noise * SPEED_DEVIATION
        s = jnp.concatenate([jnp.asarray([s for _, s in agents], f), traffic_s.astype(f)])
        speed = jnp.concatenate([jnp.full(k, AGENT_SPEED, f), traffic_speed.astype(f)])
        # Agents heading 0 (the constructor's default), the traffic the lane's at its s.
        lane_heading = heading_at(params.lanes.take(spawn_lane[k:]), traffic_s, env.bit_exact)
        heading = jnp.concatenate([jnp.zeros(k, f), lane_heading.astype(f)])
        traffic_delta = jnp.full(len(TRAFFIC), params.spawn["delta"], f).at[0].set(delta)
        delta = jnp.concatenate([jnp.zeros(k, f), traffic_delta])
        destination = jnp.zeros(k + len(TRAFFIC), jnp.int32)  # every route ends at "d"
        return place_vehicles(env, params, spawn_lane, s, speed, heading, speed, delta,
                              destination, behavior=behavior)  # fmt: skip

    def rewards(self, env, v: Vehicles, action_ids, params) -> dict:
        """highway-env's reward terms about each controlled vehicle, (K,) each.

        Source: highway_env/envs/u_turn_env.py::UTurnEnv._rewards
        """
        from jaxhighway.network_env import is_on_road

        controlled = env.controlled
        dtype = v.speed.dtype
        topo = env.topology
        lane = v.lane_index[controlled]
        side_lanes = topo.road_count[topo.road[lane]].astype(dtype)
        lo, hi = params.reward_speed_range[0], params.reward_speed_range[1]
        scaled_speed = lmap(v.speed[controlled], (lo, hi), (0, 1))
        on_road = is_on_road(params.lanes, v.position[controlled], lane, env.bit_exact)
        lane_id = topo.lane_local[lane].astype(dtype)
        return {
            "collision_reward": v.crashed[controlled].astype(dtype),
            "left_lane_reward": lane_id / jnp.maximum(side_lanes - 1, 1),
            "high_speed_reward": jnp.clip(scaled_speed, 0, 1),
            "on_road_reward": on_road.astype(dtype),
        }

    def reward(self, components: dict, params) -> jax.Array:
        """Source: highway_env/envs/u_turn_env.py::UTurnEnv._reward"""
        w = params.reward_weights
        total = weighted_sum(w, components, REWARD_TERMS)
        low, high = w["collision_reward"], w["high_speed_reward"] + w["left_lane_reward"]
        total = jnp.where(params.normalize_reward, lmap(total, (low, high), (0, 1)), total)
        return total * components["on_road_reward"]

    def terminated(self, env, v: Vehicles, params) -> jax.Array:
        """Source: highway_env/envs/u_turn_env.py::UTurnEnv._is_terminated"""
        return v.crashed[env.controlled]


U_TURN = UTurnScenario()
