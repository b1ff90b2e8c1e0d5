"""merge-v0 and merge-v1: a two-lane highway with an access ramp merging into it. Port of
highway_env/envs/merge_env.py::MergeEnv and ConnectedLaneMergeEnv (highway-env 1.12.1).

The ego (an MDPVehicle at 30 m on lane ("a", "b", 1), 30 m/s) drives among three IDM
vehicles spawned at 90, 70 and 5 m (+-5 m, on a random lane, 29, 31 and 31.5 m/s +-1) and
one IDM vehicle on the ramp (110 m on ("j", "k", 0), 20 m/s, target 30 m/s); an obstacle
closes the merge lane ("b", "c", 2) at its end. Every lane's speed limit is 20 m/s.

Reward (per controlled vehicle): lmap(-1 crashed + 0.1 lane id + 0.2 lmap(v, [20, 30],
[0, 1]) - 0.05 [action in {0, 2}] - 0.5 sum over vehicles on the merge lane of (target
speed - speed) / target speed, [collision + merging, high speed + right lane], [0, 1]),
unclipped. Terminated: crashed or x > 370 m. No time limit.

Multi-agent (jaxhighway's extension, highway-env has none): `controlled_vehicles` K <= 4
MDP vehicles, the first at highway-env's ego spot, the others at 30 m on lane 0, then 50 m
on lane 1 and lane 0; they come first in `road.vehicles`, before the traffic.
"""

import copy

import jax
import jax.numpy as jnp
import numpy as np

from jaxhighway.action_config import VEHICLE_ACTION_TYPES
from jaxhighway.config import EXTRA_DEFAULTS, HIGHWAY_DEFAULTS, _fail, _int
from jaxhighway.config_params import network_env_config, network_params_fields
from jaxhighway.network import (
    CONTINUOUS_LINE,
    DEFAULT_WIDTH,
    NONE,
    STRIPED,
    RoadNetwork,
    SineLane,
    StraightLane,
)
from jaxhighway.network_neighbours import Obstacles
from jaxhighway.observation_config import NETWORK_OBSERVATION_TYPES
from jaxhighway.rewards import weighted_sum
from jaxhighway.scenarios.placement import class_traffic_rows, place_vehicles, traffic_behaviors
from jaxhighway.types import Vehicles
from jaxhighway.utils import float_dtype, lmap

ABSTRACT_KEYS = (
    "observation", "action", "simulation_frequency", "policy_frequency",
    "other_vehicles_type", "screen_width", "screen_height", "centering_position", "scaling",
    "show_trajectories", "render_agent", "offscreen_rendering", "manual_control",
    "real_time_rendering", "neighbour_vehicles_connected_lanes",
)  # fmt: skip

MERGE_DEFAULTS = {
    "collision_reward": -1,
    "right_lane_reward": 0.1,
    "high_speed_reward": 0.2,
    "reward_speed_range": [20, 30],
    "merging_speed_reward": -0.5,
    "lane_change_reward": -0.05,
}
REWARD_TERMS = (
    "collision_reward", "right_lane_reward", "high_speed_reward", "lane_change_reward",
    "merging_speed_reward",
)  # fmt: skip

ENDS = (150.0, 80.0, 80.0, 150.0)  # before, converging, merge, after [m]
TRAFFIC = ((90.0, 29.0), (70.0, 31.0), (5.0, 31.5))  # (s [m], speed [m/s]) on ("a", "b")
MERGER_S, MERGER_SPEED, MERGER_TARGET = 110.0, 20.0, 30.0
EGO_SPEED = 30.0
# (lane id on ("a", "b"), s [m]) of controlled vehicle k; the first is highway-env's ego.
AGENT_SPOTS = ((1, 30.0), (0, 30.0), (1, 50.0), (0, 50.0))
TERMINAL_X = 370.0
IDM_DELTA = 4.0  # IDMVehicle.DELTA (merge-v0 does not randomise behaviours)


def make_road() -> tuple[RoadNetwork, list[np.ndarray]]:
    """The road and the obstacle positions.

    Source: highway_env/envs/merge_env.py::MergeEnv._make_road
    """
    net = RoadNetwork()
    ends = list(ENDS)
    c, s, n = CONTINUOUS_LINE, STRIPED, NONE
    y = [0, DEFAULT_WIDTH]
    line_type = [[c, s], [n, c]]
    line_type_merge = [[c, s], [n, s]]
    for i in range(2):
        net.add_lane("a", "b", StraightLane([0, y[i]], [sum(ends[:2]), y[i]],
                                            line_types=line_type[i]))  # fmt: skip
        net.add_lane("b", "c", StraightLane([sum(ends[:2]), y[i]], [sum(ends[:3]), y[i]],
                                            line_types=line_type_merge[i]))  # fmt: skip
        net.add_lane("c", "d", StraightLane([sum(ends[:3]), y[i]], [sum(ends), y[i]],
                                            line_types=line_type[i]))  # fmt: skip
    amplitude = 3.25
    ljk = StraightLane([0, 6.5 + 4 + 4], [ends[0], 6.5 + 4 + 4], line_types=[c, c],
                       forbidden=True)  # fmt: skip
    lkb = SineLane(
        ljk.position(ends[0], -amplitude),
        ljk.position(sum(ends[:2]), -amplitude),
        amplitude,
        2 * np.pi / (2 * ends[1]),
        np.pi / 2,
        line_types=[c, c],
        forbidden=True,
    )
    lbc = StraightLane(
        lkb.position(ends[1], 0),
        lkb.position(ends[1], 0) + [ends[2], 0],
        line_types=[n, c],
        forbidden=True,
    )
    net.add_lane("j", "k", ljk)
    net.add_lane("k", "b", lkb)
    net.add_lane("b", "c", lbc)
    return net, [lbc.position(ends[2], 0)]


class MergeScenario:
    name = "merge"
    randomized_traffic = False  # highway-env keeps the class constants
    observation_types = NETWORK_OBSERVATION_TYPES
    action_types = VEHICLE_ACTION_TYPES
    ids = ("merge-v0", "merge-v1")
    MAX_AGENTS = len(AGENT_SPOTS)
    # No time limit in highway-env; fixed-length rollouts stop here (EnvPool's cap).
    EPISODE_STEP_CAP = 200

    def default_config(self, env_id: str) -> dict:
        cfg = {k: copy.deepcopy(HIGHWAY_DEFAULTS[k]) for k in ABSTRACT_KEYS}
        cfg.update(copy.deepcopy(MERGE_DEFAULTS))
        cfg["neighbour_vehicles_connected_lanes"] = env_id == "merge-v1"
        cfg.update(EXTRA_DEFAULTS)
        cfg["controlled_vehicles"] = 1  # jaxhighway's multi-agent merge
        return cfg

    def max_agents(self, cfg: dict) -> int:
        return self.MAX_AGENTS

    def validate(self, cfg: dict) -> None:
        _int(cfg, "controlled_vehicles", 1, self.max_agents(cfg))
        low = cfg["collision_reward"] + cfg["merging_speed_reward"]
        if low == cfg["high_speed_reward"] + cfg["right_lane_reward"]:
            _fail(
                "config", "collision_reward", cfg["collision_reward"],
                "collision_reward + merging_speed_reward must differ from high_speed_reward "
                "+ right_lane_reward (the reward normalisation divides by their difference)",
            )  # fmt: skip

    def build(self, env_id: str, cfg: dict, checked: bool, bit_exact: bool):
        from jaxhighway.network_env import NetworkEnv, NetworkParams

        net, obstacles = self.road(cfg)
        spec = net.spec()
        # The agents' road sets the observation's default y range.
        env_config = network_env_config(env_id, cfg, len(net.graph["a"]["b"]),
                                        self.traffic_slots(cfg))  # fmt: skip
        f = float_dtype()

        def scalar(v):
            return jnp.asarray(v, f)

        params = NetworkParams(
            lanes=net.table(f),
            obstacles=Obstacles(
                position=jnp.asarray(np.array(obstacles), f),
                heading=jnp.zeros(len(obstacles), f),
            ),
            reward_weights={name: scalar(cfg[name]) for name in REWARD_TERMS},
            reward_speed_range=jnp.asarray(cfg["reward_speed_range"], f),
            normalize_reward=jnp.asarray(True),
            duration=scalar(np.inf),
            spawn=self.spawn_params(cfg, f),
            episode_step_cap=self.EPISODE_STEP_CAP,
            **network_params_fields(cfg),
        )
        env = NetworkEnv(self, env_config, cfg, spec, checked=checked, bit_exact=bit_exact)
        return env, params

    def road(self, cfg: dict) -> tuple[RoadNetwork, list[np.ndarray]]:
        """The road network and the obstacle positions of a resolved config."""
        return make_road()

    def traffic_slots(self, cfg: dict) -> int:
        """Traffic vehicle slots (the merger included)."""
        return len(TRAFFIC) + 1

    def spawn_params(self, cfg: dict, f) -> dict:
        """`NetworkParams.spawn`: the traffic's IDM exponent (and the generic variant's
        road lengths)."""
        return {"delta": jnp.asarray(IDM_DELTA, f)}

    # ----------------------------------------------------------------- AbstractEnv hooks
    def spawn(self, key, params, env) -> Vehicles:
        """Sample highway-env's spawn distribution (`MergeEnv._make_vehicles`)."""
        f = float_dtype()
        key_lane, key_s, key_speed = jax.random.split(key, 3)
        m = len(TRAFFIC)
        lane_id = jax.random.randint(key_lane, (m,), 0, 2)
        s = jnp.asarray([s0 for s0, _ in TRAFFIC], f) + jax.random.uniform(key_s, (m,), f, -5, 5)
        speed = jnp.asarray([v0 for _, v0 in TRAFFIC], f) + jax.random.uniform(
            key_speed, (m,), f, -1, 1
        )
        return self.vehicles(env, params, lane_id, s, speed, traffic_behaviors(key, env, params))

    def seed_draws(self, env, params, seed: int) -> tuple:
        """`vehicles`'s draws (after params) of highway-env's `reset(seed=seed)`, replayed on
        the host (lane `integers(2)`, then `uniform(-5, 5)` and `uniform(-1, 1)`, for each
        traffic vehicle in order)."""
        rng = np.random.Generator(np.random.PCG64(seed))
        lane, s, speed = [], [], []
        for s0, v0 in TRAFFIC:
            lane.append(int(rng.integers(2)))
            s.append(s0 + rng.uniform(-5.0, 5.0))
            speed.append(v0 + rng.uniform(-1.0, 1.0))
        f = float_dtype()
        return (jnp.asarray(lane), jnp.asarray(np.array(s), f),
            jnp.asarray(np.array(speed), f), class_traffic_rows(env, params),
        )  # fmt: skip

    def vehicles(self, env, params, traffic_lane, traffic_s, traffic_speed,
                 behavior=None) -> Vehicles:  # fmt: skip
        """The vehicles of an episode from the traffic's lane ids on ("a", "b") (3,), spawn
        s (3,) [m], speeds (3,) [m/s] (the agents and the merger are fixed) and every
        slot's traffic model (None: IDM only)."""
        f = float_dtype()
        spec, k = env.spec, env.num_agents
        ab = jnp.asarray([spec.lane_id(("a", "b", i)) for i in range(2)], jnp.int32)
        agent_lane = jnp.asarray([spec.lane_id(("a", "b", lane)) for lane, _ in AGENT_SPOTS[:k]])
        agent_s = jnp.asarray([s for _, s in AGENT_SPOTS[:k]], f)
        spawn_lane = jnp.concatenate(
            [agent_lane, ab[traffic_lane], jnp.asarray([spec.lane_id(("j", "k", 0))])]
        ).astype(jnp.int32)
        s = jnp.concatenate([agent_s, traffic_s.astype(f), jnp.asarray([MERGER_S], f)])
        speed = jnp.concatenate(
            [jnp.full(k, EGO_SPEED, f), traffic_speed.astype(f), jnp.asarray([MERGER_SPEED], f)]
        )
        target_speed = speed.at[-1].set(MERGER_TARGET)
        heading = jnp.zeros_like(s)  # highway-env's constructors' default
        delta = jnp.broadcast_to(params.spawn["delta"], s.shape)
        return place_vehicles(env, params, spawn_lane, s, speed, heading, target_speed, delta,
                              behavior=behavior)  # fmt: skip

    def rewards(self, env, v: Vehicles, action_ids, params) -> dict:
        """highway-env's reward terms about each controlled vehicle, (K,) each.

        Source: highway_env/envs/merge_env.py::MergeEnv._rewards
        """
        controlled = env.controlled
        dtype = v.speed.dtype
        lane_number = jnp.asarray([name[2] for name in env.spec.names], dtype)
        # highway-env names the merge lane ("b", "c", 2) whatever the lane count.
        names = env.spec.names
        merge_lane = names.index(("b", "c", 2)) if ("b", "c", 2) in names else -1
        on_merge = v.lane_index == merge_lane
        if env.env_config.continuous_action:  # a plain Vehicle is no ControlledVehicle
            on_merge = on_merge & ~v.is_controlled
        if v.present is not None:
            on_merge = on_merge & v.present
        merging = jnp.zeros((), dtype)
        for u in range(v.speed.shape[0]):  # Python's sum, in road.vehicles order
            term = (v.target_speed[u] - v.speed[u]) / v.target_speed[u]
            merging = merging + jnp.where(on_merge[u], term, 0.0)
        lo, hi = params.reward_speed_range[0], params.reward_speed_range[1]
        k = len(controlled)
        return {
            "collision_reward": v.crashed[controlled].astype(dtype),
            "right_lane_reward": lane_number[v.lane_index[controlled]] / 1,
            "high_speed_reward": lmap(v.speed[controlled], (lo, hi), (0, 1)),
            "lane_change_reward": ((action_ids == 0) | (action_ids == 2)).astype(dtype),
            "merging_speed_reward": jnp.broadcast_to(merging, (k,)),
        }

    def reward(self, components: dict, params) -> jax.Array:
        """Source: highway_env/envs/merge_env.py::MergeEnv._reward"""
        w = params.reward_weights
        total = weighted_sum(w, components, REWARD_TERMS)
        low = w["collision_reward"] + w["merging_speed_reward"]
        high = w["high_speed_reward"] + w["right_lane_reward"]
        return lmap(total, (low, high), (0, 1))

    def terminated(self, env, v: Vehicles, params) -> jax.Array:
        """Source: highway_env/envs/merge_env.py::MergeEnv._is_terminated"""
        controlled = env.controlled
        return v.crashed[controlled] | (v.position[controlled, 0] > TERMINAL_X)


MERGE = MergeScenario()
