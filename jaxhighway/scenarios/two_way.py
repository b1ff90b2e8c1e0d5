"""two-way-v0: overtaking on a two-way road with oncoming traffic. Port of
highway_env/envs/two_way_env.py::TwoWayEnv (highway-env 1.12.1).

Road (800 m): two lanes "a" -> "b" (y = 0 and 4) and one lane "b" -> "a" on the centre
line of the first, driven the other way (the closest lane's heading term tells them apart).

Vehicles, in `road.vehicles` order: the ego (an MDPVehicle at (30, 4), 30 m/s, heading 0,
speeds [20, 25, 30]); three IDM vehicles on ("a", "b", 1) at s = 70 + 40 i + 10 N, heading
the lane's at 70 + 40 i, speed 24 + 2 N; two oncoming ones on ("b", "a", 0) at
s = 200 + 100 i + 10 N, speed 20 + 5 N (N: a standard normal, drawn s then speed per
vehicle in that order). No traffic changes lane; no routes.

Reward (per controlled vehicle, neither normalised nor multiplied by on_road):
`high_speed_reward` speed index / (speeds - 1) + `left_lane_reward` (lanes - 1 - target
lane id) / (lanes - 1) on the vehicle's road (the oncoming lane, id 0, is rewarded).
Terminated: crashed. Truncated: after `max_episode_steps` (15) env steps, the TimeLimit
highway-env registers the id with (the env itself has no time limit).

Multi-agent (jaxhighway's extension, highway-env has none): `controlled_vehicles` K <= 2,
the second 20 m behind the ego on its lane at the same speed.
"""

import copy

import jax
import jax.numpy as jnp
import numpy as np

from jaxhighway.action_config import VEHICLE_ACTION_TYPES
from jaxhighway.config import EXTRA_DEFAULTS, HIGHWAY_DEFAULTS, _int
from jaxhighway.config_params import network_env_config, network_params_fields
from jaxhighway.lanes import heading_at
from jaxhighway.network import CONTINUOUS_LINE, DEFAULT_WIDTH, NONE, STRIPED, RoadNetwork
from jaxhighway.network import StraightLane as Straight
from jaxhighway.network_neighbours import Obstacles
from jaxhighway.observation_config import NETWORK_OBSERVATION_TYPES
from jaxhighway.rewards import weighted_sum
from jaxhighway.scenarios.merge import ABSTRACT_KEYS
from jaxhighway.scenarios.placement import class_traffic_rows, place_vehicles, traffic_behaviors
from jaxhighway.types import Vehicles
from jaxhighway.utils import float_dtype

TWO_WAY_DEFAULTS = {
    "observation": {"type": "TimeToCollision", "horizon": 5},
    "action": {"type": "DiscreteMetaAction"},
    "collision_reward": 0,
    "left_lane_constraint": 1,
    "left_lane_reward": 0.2,
    "high_speed_reward": 0.8,
}
# The registered TimeLimit (gymnasium's max_episode_steps), a jaxhighway key here.
MAX_EPISODE_STEPS = 15
REWARD_TERMS = ("high_speed_reward", "left_lane_reward")
LENGTH = 800.0
EGO_S, EGO_SPEED, AGENT_GAP = 30.0, 30.0, 20.0
IDM_DELTA = 4.0  # IDMVehicle.DELTA (no randomize_behavior here)
# (lane, s0 [m], s spread, speed0 [m/s], speed spread) of each traffic vehicle in order.
TRAFFIC = tuple((("a", "b", 1), 70.0 + 40.0 * i, 10.0, 24.0, 2.0) for i in range(3)) + tuple(
    (("b", "a", 0), 200.0 + 100.0 * i, 10.0, 20.0, 5.0) for i in range(2)
)


def make_road(length: float = LENGTH) -> RoadNetwork:
    """Source: highway_env/envs/two_way_env.py::TwoWayEnv._make_road"""
    net = RoadNetwork()
    net.add_lane("a", "b", Straight([0, 0], [length, 0], line_types=(CONTINUOUS_LINE, STRIPED)))
    net.add_lane("a", "b", Straight([0, DEFAULT_WIDTH], [length, DEFAULT_WIDTH],
                                    line_types=(NONE, CONTINUOUS_LINE)))  # fmt: skip
    net.add_lane("b", "a", Straight([length, 0], [0, 0], line_types=(NONE, NONE)))
    return net


class TwoWayScenario:
    randomized_traffic = False  # highway-env keeps the class constants
    name = "two-way"
    ids = ("two-way-v0",)
    observation_types = NETWORK_OBSERVATION_TYPES
    action_types = VEHICLE_ACTION_TYPES  # validate() refuses the kinematic ones
    MAX_AGENTS = 2

    def default_config(self, env_id: str) -> dict:
        cfg = {k: copy.deepcopy(HIGHWAY_DEFAULTS[k]) for k in ABSTRACT_KEYS}
        cfg.update(copy.deepcopy(TWO_WAY_DEFAULTS))
        cfg.update(EXTRA_DEFAULTS)
        cfg["controlled_vehicles"] = 1  # jaxhighway's multi-agent two-way road
        cfg["max_episode_steps"] = MAX_EPISODE_STEPS
        return cfg

    def validate(self, cfg: dict) -> None:
        action = cfg["action"].get("action_config", cfg["action"])["type"]
        if action != "DiscreteMetaAction":
            raise ValueError(
                f"action type {action!r} is not available on two-way-v0: its reward reads the "
                "controlled vehicle's speed_index and target lane, which a plain kinematic "
                f"Vehicle ({action}) has not (highway-env 1.12.1 raises AttributeError); "
                "use 'DiscreteMetaAction'"
            )
        _int(cfg, "controlled_vehicles", 1, self.MAX_AGENTS)
        _int(cfg, "max_episode_steps", 1, 10**6)

    def build(self, env_id: str, cfg: dict, checked: bool, bit_exact: bool):
        from jaxhighway.network_env import NetworkEnv, NetworkParams

        net = make_road()
        spec = net.spec()
        env_config = network_env_config(env_id, cfg, len(net.graph["a"]["b"]), len(TRAFFIC))
        f = float_dtype()
        params = NetworkParams(
            lanes=net.table(f),
            obstacles=Obstacles.none(f),
            reward_weights={name: jnp.asarray(cfg[name], f) for name in REWARD_TERMS},
            reward_speed_range=jnp.asarray([0.0, 1.0], f),  # unused: the reward uses the index
            normalize_reward=jnp.asarray(False),
            duration=jnp.asarray(np.inf, f),
            spawn={"delta": jnp.asarray(IDM_DELTA, f)},
            episode_step_cap=int(cfg["max_episode_steps"]),
            truncate_at_step_cap=True,
            **network_params_fields(cfg),
        )
        env = NetworkEnv(self, env_config, cfg, spec, checked, bit_exact,
                         traffic_lane_changes=False)  # fmt: skip
        return env, params

    # ----------------------------------------------------------------- AbstractEnv hooks
    def spawn(self, key, params, env) -> Vehicles:
        """Sample highway-env's spawn distribution (`TwoWayEnv._make_vehicles`)."""
        normal = jax.random.normal(key, (len(TRAFFIC), 2), float_dtype())
        behavior = traffic_behaviors(key, env, params)
        return self.vehicles(env, params, normal[:, 0], normal[:, 1], behavior)

    def seed_draws(self, env, params, seed: int) -> tuple:
        """`vehicles`'s draws (after params) of highway-env's `reset(seed=seed)`, replayed on
        the host (`normal()` for s, then for the speed, per traffic vehicle in order)."""
        rng = np.random.Generator(np.random.PCG64(seed))
        draws = np.array([[rng.normal(), rng.normal()] for _ in TRAFFIC])
        f = float_dtype()
        return (jnp.asarray(draws[:, 0], f), jnp.asarray(draws[:, 1], f),
                class_traffic_rows(env, params))  # fmt: skip

    def vehicles(self, env, params, s_noise, speed_noise, behavior=None) -> Vehicles:
        """The vehicles of an episode from the traffic's standard-normal draws for s and
        speed, (5,) each, and every slot's traffic model (None: IDM only)."""
        f = float_dtype()
        spec, k = env.spec, env.num_agents
        ego_lane = spec.lane_id(("a", "b", 1))
        traffic_lane = [spec.lane_id(lane) for lane, *_ in TRAFFIC]
        spawn_lane = jnp.asarray([ego_lane] * k + traffic_lane, jnp.int32)
        s0 = jnp.asarray([s for _, s, *_ in TRAFFIC], f)
        s_spread = jnp.asarray([ds for _, _, ds, _, _ in TRAFFIC], f)
        speed0 = jnp.asarray([v for *_, v, _ in TRAFFIC], f)
        speed_spread = jnp.asarray([dv for *_, dv in TRAFFIC], f)
        traffic_s = s0 + s_spread * s_noise.astype(f)
        traffic_speed = speed0 + speed_spread * speed_noise.astype(f)
        agent_s = jnp.asarray([EGO_S - AGENT_GAP * i for i in range(k)], f)
        s = jnp.concatenate([agent_s, traffic_s])
        speed = jnp.concatenate([jnp.full(k, EGO_SPEED, f), traffic_speed])
        # The agents' heading is 0 (the constructor's default), the traffic's the lane's
        # at its nominal s (both straight lanes': 0 and pi).
        lane_heading = heading_at(params.lanes.take(spawn_lane[k:]), s0, env.bit_exact)
        heading = jnp.concatenate([jnp.zeros(k, f), lane_heading.astype(f)])
        delta = jnp.broadcast_to(params.spawn["delta"], s.shape)
        return place_vehicles(env, params, spawn_lane, s, speed, heading, speed, delta,
                              behavior=behavior)  # fmt: skip

    def rewards(self, env, v: Vehicles, action_ids, params) -> dict:
        """highway-env's reward terms about each controlled vehicle, (K,) each.

        Source: highway_env/envs/two_way_env.py::TwoWayEnv._rewards
        """
        controlled = env.controlled
        dtype = v.speed.dtype
        topo = env.topology
        side_lanes = topo.road_count[topo.road[v.lane_index[controlled]]].astype(dtype)
        target_id = topo.lane_local[v.target_lane_index[controlled]].astype(dtype)
        speeds = params.target_speeds.shape[0]
        # highway-env divides by zero (and raises) on a one-lane road, which the agents
        # reach only driving backwards on the oncoming lane: the term reads 0 there.
        lanes_minus_one = jnp.maximum(side_lanes - 1, 1)
        left = jnp.where(side_lanes > 1, (side_lanes - 1 - target_id) / lanes_minus_one, 0.0)
        return {
            "high_speed_reward": v.speed_index[controlled].astype(dtype) / max(speeds - 1, 1),
            "left_lane_reward": left,
        }

    def reward(self, components: dict, params) -> jax.Array:
        """Source: highway_env/envs/two_way_env.py::TwoWayEnv._reward"""
        return weighted_sum(params.reward_weights, components, REWARD_TERMS)

    def terminated(self, env, v: Vehicles, params) -> jax.Array:
        """Source: highway_env/envs/two_way_env.py::TwoWayEnv._is_terminated"""
        return v.crashed[env.controlled]


TWO_WAY = TwoWayScenario()
