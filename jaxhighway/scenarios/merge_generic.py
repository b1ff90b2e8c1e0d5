"""merge-generic-v0 and merge-generic-v1: merge-v0 with configurable lanes, section
lengths and traffic count. Port of highway_env/envs/merge_env.py::MergeGenericEnv and
ConnectedLaneMergeGenericEnv (highway-env 1.12.1).

The highway has `lanes_count` lanes (y = 4 k, speed limit 30 m/s) in three sections
a -> b (before + converge), b -> c (parallel) and c -> d (after); the ramp j -> k -> b
(speed limit 30 m/s) ends in the merge lane ("b", "c", lanes_count), closed by an
obstacle at its end. The ego (an MDPVehicle at 30 m on the right-most lane
("a", "b", lanes_count - 1), 30 m/s) drives among `vehicles_count` IDM vehicles, each
placed with up to 10 tries: a lane uniform on ("a", "b"), s ~ U(0, before + converge +
parallel) (extrapolated past the end of a -> b), kept if more than 15 m from every vehicle
already on that lane (the ego included), speed 30 + U(-2, 2) m/s; a vehicle whose 10 tries
all fail is left out (an absent slot, `Vehicles.present`). The merger starts at 60 m on
("j", "k", 0) at 20 m/s, target 30 m/s.

Reward as merge-v0's (its merging term watches lane ("b", "c", 2), as highway-env's
does whatever the lane count). Terminated: crashed or x > before + converge + parallel +
after - 90 m. No time limit.

Multi-agent (jaxhighway's extension): `controlled_vehicles` K <= min(4, 2 lanes_count)
MDP vehicles at 30 m on the lanes from the right-most, then at 50 m; every agent's spot
counts as taken for the traffic's tries.
"""

import jax
import jax.numpy as jnp
import numpy as np

from jaxhighway.config import _fail, _int, _real
from jaxhighway.network import (
    CONTINUOUS_LINE,
    DEFAULT_WIDTH,
    STRIPED,
    RoadNetwork,
    SineLane,
    StraightLane,
    straight_road_network,
)
from jaxhighway.scenarios.merge import EGO_SPEED, MERGER_SPEED, MERGER_TARGET, MergeScenario
from jaxhighway.scenarios.placement import (
    class_traffic_rows,
    place_in_turn,
    place_vehicles,
    traffic_behaviors,
)
from jaxhighway.types import Vehicles
from jaxhighway.utils import float_dtype

GENERIC_DEFAULTS = {
    "lanes_count": 2,
    "vehicles_count": 3,
    "before_merge_length": 150,
    "converge_merge_length": 80,
    "parallel_merge_length": 80,
    "after_merge_length": 150,
}
SECTIONS = ("before_merge_length", "converge_merge_length", "parallel_merge_length")
MAX_LANES = 10
MAX_TRAFFIC = 100  # slots are dense: every vehicle sees every other one
EGO_S = 30.0
MERGER_S = EGO_S + 30.0
TRIES, SAFE_DISTANCE = 10, 15.0  # [-], [m]
SPEED, SPEED_SPREAD = 30.0, 2.0  # traffic speed 30 + U(-2, 2) m/s
END_MARGIN = 90.0  # terminated past the road's end minus this [m]


def agent_spots(lanes: int) -> tuple[tuple[int, float], ...]:
    """(lane id on ("a", "b"), s [m]) of each controlled vehicle; the first is the ego."""
    return tuple((lanes - 1 - i, s) for s in (EGO_S, EGO_S + 20.0) for i in range(lanes))[:4]


def make_road(cfg: dict) -> tuple[RoadNetwork, list[np.ndarray]]:
    """The road and the obstacle positions.

    Source: highway_env/envs/merge_env.py::MergeGenericEnv._make_road
    """
    lanes = int(cfg["lanes_count"])
    pre, converge, parallel, after = (float(cfg[k]) for k in (*SECTIONS, "after_merge_length"))
    net = RoadNetwork()
    straight_road_network(lanes, start=0, length=pre + converge, nodes_str=("a", "b"),
                          speed_limit=30, net=net)  # fmt: skip
    straight_road_network(lanes, start=pre + converge, length=parallel, nodes_str=("b", "c"),
                          speed_limit=30, net=net)  # fmt: skip
    straight_road_network(lanes, start=pre + converge + parallel, length=after,
                          nodes_str=("c", "d"), speed_limit=30, net=net)  # fmt: skip
    amplitude = 3.25
    y_parallel = lanes * DEFAULT_WIDTH
    y_approach = y_parallel + 2 * amplitude
    c = CONTINUOUS_LINE
    ljk = StraightLane([0, y_approach], [pre, y_approach], line_types=[c, c], forbidden=True,
                       speed_limit=30)  # fmt: skip
    lkb = SineLane([pre, y_parallel + amplitude], [pre + converge, y_parallel + amplitude],
                   amplitude, 2 * np.pi / (2 * converge), np.pi / 2, line_types=[c, c],
                   forbidden=True, speed_limit=30)  # fmt: skip
    lbc = StraightLane([pre + converge, y_parallel], [pre + converge + parallel, y_parallel],
                       line_types=[STRIPED, c], forbidden=True, speed_limit=30)  # fmt: skip
    net.add_lane("j", "k", ljk)
    net.add_lane("k", "b", lkb)
    net.add_lane("b", "c", lbc)
    return net, [lbc.position(parallel, 0)]


class MergeGenericScenario(MergeScenario):
    name = "merge-generic"
    ids = ("merge-generic-v0", "merge-generic-v1")
    partial_spawn = True  # a traffic vehicle may find no spot: absent slots

    def default_config(self, env_id: str) -> dict:
        cfg = super().default_config("merge-v1" if env_id.endswith("v1") else "merge-v0")
        cfg.update(GENERIC_DEFAULTS)
        return cfg

    def max_agents(self, cfg: dict) -> int:
        return len(agent_spots(_int(cfg, "lanes_count", 1, MAX_LANES)))

    def validate(self, cfg: dict) -> None:
        _int(cfg, "vehicles_count", 0, MAX_TRAFFIC)
        for key in SECTIONS:
            _real(cfg, key, positive=True)
        if _real(cfg, "after_merge_length") < END_MARGIN:
            _fail("config", "after_merge_length", cfg["after_merge_length"],
                  f"it must be >= {END_MARGIN:g} (highway-env asserts it)")  # fmt: skip
        super().validate(cfg)

    def road(self, cfg: dict):
        return make_road(cfg)

    def traffic_slots(self, cfg: dict) -> int:
        return int(cfg["vehicles_count"]) + 1  # and the merger

    def spawn_params(self, cfg: dict, f) -> dict:
        pre, converge, parallel, after = (float(cfg[k]) for k in (*SECTIONS, "after_merge_length"))
        return {
            **super().spawn_params(cfg, f),
            "max_s": jnp.asarray(pre + converge + parallel, f),
            "terminal_x": jnp.asarray(pre + converge + parallel + after - END_MARGIN, f),
        }

    # ----------------------------------------------------------------- AbstractEnv hooks
    def spawn(self, key, params, env) -> Vehicles:
        """Sample highway-env's spawn (`MergeGenericEnv._make_vehicles`) on device: every
        try's lane and s drawn at once, the first clear try of each vehicle in turn."""
        f = float_dtype()
        m = env.env_config.vehicles_count - 1
        lanes = env.env_config.lanes_count
        key_lane, key_s, key_speed = jax.random.split(key, 3)
        tries = {
            "lane": jax.random.randint(key_lane, (m, TRIES), 0, lanes),
            "s": jax.random.uniform(key_s, (m, TRIES), f, 0, params.spawn["max_s"]),
        }
        spots = agent_spots(lanes)[: env.num_agents]
        fixed = {"lane": jnp.asarray([lane for lane, _ in spots]),
                 "s": jnp.asarray([s for _, s in spots], f)}  # fmt: skip

        def clash(a, b):
            same_lane = a["lane"][:, None] == b["lane"][None, :]
            return same_lane & ~(jnp.abs(a["s"][:, None] - b["s"][None, :]) > SAFE_DISTANCE)

        first, placed = place_in_turn(tries, fixed, clash)
        pick = jax.tree.map(lambda a: jnp.take_along_axis(a, first[:, None], 1)[:, 0], tries)
        speed = SPEED + jax.random.uniform(key_speed, (m,), f, -SPEED_SPREAD, SPEED_SPREAD)
        behavior = traffic_behaviors(key, env, params)
        return self.vehicles(env, params, pick["lane"], pick["s"], speed, placed, behavior)

    def seed_draws(self, env, params, seed: int) -> tuple:
        """`vehicles`'s draws (after params) of highway-env's `reset(seed=seed)`, replayed on
        the host (for each traffic vehicle, up to 10 tries of `integers(lanes)` then
        `uniform(0, max_s)`, and `uniform(-2, 2)` for the speed once a try is clear)."""
        rng = np.random.Generator(np.random.PCG64(seed))
        lanes = env.env_config.lanes_count
        m = env.env_config.vehicles_count - 1
        max_s = float(params.spawn["max_s"])
        taken = {lane: [] for lane in range(lanes)}
        for lane, s in agent_spots(lanes)[: env.num_agents]:
            taken[lane].append(s)
        lane_ids, s_values, speeds, placed = [], [], [], []
        for _ in range(m):
            for _ in range(TRIES):
                lane = int(rng.integers(lanes))
                s = rng.uniform(0, max_s)
                if all(abs(s - p) > SAFE_DISTANCE for p in taken[lane]):
                    taken[lane].append(s)
                    lane_ids.append(lane)
                    s_values.append(s)
                    speeds.append(SPEED + rng.uniform(-SPEED_SPREAD, SPEED_SPREAD))
                    placed.append(True)
                    break
            else:
                lane_ids.append(0), s_values.append(0.0), speeds.append(0.0), placed.append(False)
        f = float_dtype()
        return (jnp.asarray(lane_ids, jnp.int32), jnp.asarray(np.array(s_values), f),
            jnp.asarray(np.array(speeds), f), jnp.asarray(placed, bool),
            class_traffic_rows(env, params),
        )  # fmt: skip

    def vehicles(self, env, params, traffic_lane, traffic_s, traffic_speed, placed,
                 behavior=None) -> Vehicles:  # fmt: skip
        """The vehicles of an episode from the traffic's lane ids on ("a", "b") (M,), s
        (M,) [m], speeds (M,) [m/s], whether each was placed (M,) and every slot's
        traffic model (None: IDM only); the placed ones and the merger come first, the
        absent slots last."""
        f = float_dtype()
        spec, k = env.spec, env.num_agents
        lanes = env.env_config.lanes_count
        ab = jnp.asarray([spec.lane_id(("a", "b", i)) for i in range(lanes)], jnp.int32)
        spots = agent_spots(lanes)[:k]
        spawn_lane = jnp.concatenate([
            ab[jnp.asarray([lane for lane, _ in spots])], ab[traffic_lane],
            jnp.asarray([spec.lane_id(("j", "k", 0))]),
        ]).astype(jnp.int32)  # fmt: skip
        s = jnp.concatenate([jnp.asarray([s for _, s in spots], f), traffic_s.astype(f),
                             jnp.asarray([MERGER_S], f)])  # fmt: skip
        speed = jnp.concatenate([jnp.full(k, EGO_SPEED, f), traffic_speed.astype(f),
                                 jnp.asarray([MERGER_SPEED], f)])  # fmt: skip
        target_speed = speed.at[-1].set(MERGER_TARGET)
        present = jnp.concatenate([jnp.ones(k, bool), placed, jnp.ones(1, bool)])
        heading = jnp.zeros_like(s)
        delta = jnp.broadcast_to(params.spawn["delta"], s.shape)
        return place_vehicles(env, params, spawn_lane, s, speed, heading, target_speed, delta,
                              present=present, behavior=behavior)  # fmt: skip

    def terminated(self, env, v: Vehicles, params) -> jax.Array:
        """Source: highway_env/envs/merge_env.py::MergeGenericEnv._is_terminated"""
        controlled = env.controlled
        return v.crashed[controlled] | (v.position[controlled, 0] > params.spawn["terminal_x"])


MERGE_GENERIC = MergeGenericScenario()
