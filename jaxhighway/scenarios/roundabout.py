"""roundabout-v0 and roundabout-v1: a two-lane roundabout with four entries and exits.
Port of highway_env/envs/roundabout_env.py::RoundaboutEnv and ConnectedLaneRoundaboutEnv
(highway-env 1.12.1).

The ego (an MDPVehicle at 125 m on ("ser", "ses", 0), 8 m/s, speeds [0, 8, 16]) enters
from the south and plans its route to the north exit ("nxs"). Four IDM vehicles with
random exponents (`randomize_behavior`, delta ~ U[3.5, 4.5]) and routes to a random exit
among ("exr", "sxr", "nxr"): the incoming one on ("we", "sx", 1) at 5 m, two on
("we", "sx", 0) at 20 and -20 m (extrapolated back round the ring), and the entering one
on ("eer", "ees", 0) at 50 m; s +- 2 N(0, 1) m, speed 16 +- 2 N(0, 1) m/s, drawn in that
order (N: standard normal). Every lane's speed limit is 20 m/s; no time-varying traffic.

Reward (per controlled vehicle): -1 crashed + 0.2 speed index / 2 - 0.05 [action in {0,
2}], mapped from [collision, high speed] to [0, 1] with `normalize_reward`, times
on_road (the speed index is the commanded one on [0, 8, 16], divided by 2 as highway-env
divides by its default grid's size - 1). Terminated: crashed. Truncated: 11 s.

Multi-agent (jaxhighway's extension, highway-env has none): `controlled_vehicles` K <= 4
MDP vehicles, first in `road.vehicles`: the ego, then one at 125 m on the north, west and
east entries, each planning to the exit opposite its entry.
"""

import copy

import jax
import jax.numpy as jnp
import numpy as np

from jaxhighway.action_config import DISCRETE_META_DEFAULTS, VEHICLE_ACTION_TYPES
from jaxhighway.config import EXTRA_DEFAULTS, HIGHWAY_DEFAULTS, _fail, _int, _is_int, _real
from jaxhighway.config_params import network_env_config, network_params_fields
from jaxhighway.controller import speed_to_index
from jaxhighway.lanes import heading_at
from jaxhighway.network import (
    CONTINUOUS,
    NONE,
    STRIPED,
    CircularLane,
    RoadNetwork,
    SineLane,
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

ROUNDABOUT_DEFAULTS = {
    "observation": {
        "type": "Kinematics",
        "absolute": True,
        "features_range": {"x": [-100, 100], "y": [-100, 100], "vx": [-15, 15], "vy": [-15, 15]},
    },
    "action": {"type": "DiscreteMetaAction", "target_speeds": [0, 8, 16]},
    "incoming_vehicle_destination": None,
    "collision_reward": -1,
    "high_speed_reward": 0.2,
    "right_lane_reward": 0,
    "lane_change_reward": -0.05,
    "screen_width": 600,
    "screen_height": 600,
    "centering_position": [0.5, 0.6],
    "duration": 11,
    "normalize_reward": True,
}
REWARD_TERMS = ("collision_reward", "high_speed_reward", "lane_change_reward", "on_road_reward")
# MDPVehicle.DEFAULT_TARGET_SPEEDS.size - 1: the high-speed term's divisor, whatever grid.
SPEED_INDEX_SCALE = 2

EXITS = ("exr", "sxr", "nxr")  # the traffic's destinations
# (spawn lane, s [m]) of the traffic, in road.vehicles order: incoming, two on the ring,
# entering.
TRAFFIC = ((("we", "sx", 1), 5.0), (("we", "sx", 0), 20.0), (("we", "sx", 0), -20.0),
           (("eer", "ees", 0), 50.0))  # fmt: skip
POSITION_DEVIATION = SPEED_DEVIATION = 2.0
TRAFFIC_SPEED = 16.0
# Controlled vehicle k: (spawn lane, destination); the first is highway-env's ego.
AGENT_SPOTS = ((("ser", "ses", 0), "nxs"), (("ner", "nes", 0), "sxs"),
               (("wer", "wes", 0), "exs"), (("eer", "ees", 0), "wxs"))  # fmt: skip
AGENT_S, AGENT_HEADING_S, AGENT_SPEED = 125.0, 140.0, 8.0
DESTINATIONS = EXITS + tuple(d for _, d in AGENT_SPOTS)


def make_road() -> RoadNetwork:
    """Source: highway_env/envs/roundabout_env.py::RoundaboutEnv._make_road"""
    center, radius, alpha = [0, 0], 20, 24  # [m], [m], [deg]
    net = RoadNetwork()
    radii = [radius, radius + 4]
    n, c, s = NONE, CONTINUOUS, STRIPED
    line = [[c, s], [n, c]]
    ring = (
        ("se", "ex", 90 - alpha, alpha), ("ex", "ee", alpha, -alpha),
        ("ee", "nx", -alpha, -90 + alpha), ("nx", "ne", -90 + alpha, -90 - alpha),
        ("ne", "wx", -90 - alpha, -180 + alpha), ("wx", "we", -180 + alpha, -180 - alpha),
        ("we", "sx", 180 - alpha, 90 + alpha), ("sx", "se", 90 + alpha, 90 - alpha),
    )  # fmt: skip
    for lane in [0, 1]:
        for f, t, start, end in ring:
            net.add_lane(f, t, CircularLane(center, radii[lane], np.deg2rad(start),
                                            np.deg2rad(end), clockwise=False,
                                            line_types=line[lane]))  # fmt: skip
    access, dev, a = 170, 85, 5  # [m]
    delta_st = 0.2 * dev
    delta_en = dev - delta_st
    w = 2 * np.pi / dev
    p0, p1 = -np.pi / 2, -np.pi / 2 + w * delta_en  # entry and exit sine phases

    def entry(r, si, straight_start, straight_end, sine_start, sine_end):
        net.add_lane(r, si, StraightLane(straight_start, straight_end, line_types=(s, c)))
        net.add_lane(si, si[:2], SineLane(sine_start, sine_end, a, w, p0, line_types=(c, c)))

    def exit_(x, xs, xr, sine_start, sine_end, straight_start, straight_end):
        net.add_lane(x, xs, SineLane(sine_start, sine_end, a, w, p1, line_types=(c, c)))
        net.add_lane(xs, xr, StraightLane(straight_start, straight_end, line_types=(n, c)))

    entry("ser", "ses", [2, access], [2, dev / 2], [2 + a, dev / 2], [2 + a, dev / 2 - delta_st])
    exit_("sx", "sxs", "sxr", [-2 - a, -dev / 2 + delta_en], [-2 - a, dev / 2], [-2, dev / 2],
          [-2, access])  # fmt: skip
    entry("eer", "ees", [access, -2], [dev / 2, -2], [dev / 2, -2 - a],
          [dev / 2 - delta_st, -2 - a])  # fmt: skip
    exit_("ex", "exs", "exr", [-dev / 2 + delta_en, 2 + a], [dev / 2, 2 + a], [dev / 2, 2],
          [access, 2])  # fmt: skip
    entry("ner", "nes", [-2, -access], [-2, -dev / 2], [-2 - a, -dev / 2],
          [-2 - a, -dev / 2 + delta_st])  # fmt: skip
    exit_("nx", "nxs", "nxr", [2 + a, dev / 2 - delta_en], [2 + a, -dev / 2], [2, -dev / 2],
          [2, -access])  # fmt: skip
    entry("wer", "wes", [-access, 2], [-dev / 2, 2], [-dev / 2, 2 + a],
          [-dev / 2 + delta_st, 2 + a])  # fmt: skip
    exit_("wx", "wxs", "wxr", [dev / 2 - delta_en, -2 - a], [-dev / 2, -2 - a], [-dev / 2, -2],
          [-access, -2])  # fmt: skip
    return net


class RoundaboutScenario:
    name = "roundabout"
    ids = ("roundabout-v0", "roundabout-v1")
    observation_types = NETWORK_OBSERVATION_TYPES
    action_types = VEHICLE_ACTION_TYPES
    MAX_AGENTS = len(AGENT_SPOTS)
    randomized_traffic = True  # randomize_behavior on every traffic vehicle

    def default_config(self, env_id: str) -> dict:
        cfg = {k: copy.deepcopy(HIGHWAY_DEFAULTS[k]) for k in ABSTRACT_KEYS}
        cfg.update(copy.deepcopy(ROUNDABOUT_DEFAULTS))
        cfg["neighbour_vehicles_connected_lanes"] = env_id == "roundabout-v1"
        cfg.update(EXTRA_DEFAULTS)
        cfg["controlled_vehicles"] = 1  # jaxhighway's multi-agent roundabout
        return cfg

    def validate(self, cfg: dict) -> None:
        _int(cfg, "controlled_vehicles", 1, self.MAX_AGENTS)
        _real(cfg, "duration", positive=True)
        self.validate_destination(cfg)
        if cfg["normalize_reward"] and cfg["collision_reward"] == cfg["high_speed_reward"]:
            _fail("config", "collision_reward", cfg["collision_reward"],
                  "with normalize_reward it must differ from high_speed_reward (the "
                  "normalisation divides by their difference)")  # fmt: skip

    def validate_destination(self, cfg: dict) -> None:
        """`incoming_vehicle_destination`: None or an index into `EXITS` (Python's
        negative indices allowed, stored non-negative)."""
        dest = cfg["incoming_vehicle_destination"]
        if dest is not None:
            if not (_is_int(dest) and -len(EXITS) <= dest < len(EXITS)):
                _fail("config", "incoming_vehicle_destination", dest,
                      f"it must be None (random) or an int in [{-len(EXITS)}, "
                      f"{len(EXITS) - 1}] indexing {list(EXITS)}")  # fmt: skip
            cfg["incoming_vehicle_destination"] = int(dest) % len(EXITS)

    def build(self, env_id: str, cfg: dict, checked: bool, bit_exact: bool):
        from jaxhighway.network_env import NetworkEnv, NetworkParams

        net = self.road(cfg)
        spec = net.spec()
        # highway-env's default observation y range is fixed at the first observation
        # by the observer's road: the agents start on single-lane entries.
        env_config = network_env_config(env_id, cfg, 1, self.traffic_slots(cfg))
        f = float_dtype()

        def scalar(v):
            return jnp.asarray(v, f)

        weights = {name: scalar(cfg.get(name, 0)) for name in REWARD_TERMS}
        params = NetworkParams(
            lanes=net.table(f),
            obstacles=Obstacles.none(f),
            reward_weights=weights,
            reward_speed_range=jnp.asarray([0.0, 1.0], f),  # unused: the reward uses the index
            normalize_reward=jnp.asarray(bool(cfg["normalize_reward"])),
            duration=scalar(cfg["duration"]),
            spawn=self.spawn_params(cfg, f),
            **network_params_fields(cfg),
        )
        routes = route_table(spec, self.destinations)
        env = NetworkEnv(self, env_config, cfg, spec, checked, bit_exact, routes)
        return env, params

    destinations = DESTINATIONS  # every route's end: the traffic's, then the agents'

    def road(self, cfg: dict) -> RoadNetwork:
        """The road network of a resolved config."""
        return make_road()

    def traffic_slots(self, cfg: dict) -> int:
        return len(TRAFFIC)

    def spawn_params(self, cfg: dict, f) -> dict:
        """`NetworkParams.spawn`: the configured destination index (-1: random)."""
        incoming = cfg["incoming_vehicle_destination"]
        return {"incoming_destination": jnp.asarray(-1 if incoming is None else incoming)}

    # ----------------------------------------------------------------- AbstractEnv hooks
    def spawn(self, key, params, env) -> Vehicles:
        """Sample highway-env's spawn distribution (`RoundaboutEnv._make_vehicles`)."""
        f = float_dtype()
        m = len(TRAFFIC)
        key_normal, key_dest, key_delta = jax.random.split(key, 3)
        normal = jax.random.normal(key_normal, (m, 2), f)
        destination = jax.random.randint(key_dest, (m,), 0, len(EXITS))
        incoming = params.spawn["incoming_destination"]
        destination = destination.at[0].set(jnp.where(incoming >= 0, incoming, destination[0]))
        lo, hi = params.idm.delta_range[0], params.idm.delta_range[1]
        delta = jax.random.uniform(key_delta, (m,), f, lo, hi)
        behavior = traffic_behaviors(key, env, params)
        return self.vehicles(env, params, normal[:, 0], normal[:, 1], destination, delta, behavior)

    def seed_draws(self, env, params, seed: int) -> tuple:
        """`vehicles`'s draws (after params) of highway-env's `reset(seed=seed)`, replayed on
        the host (for each traffic vehicle in order: `normal()` for s, `normal()` for the
        speed, the destination's `choice` unless configured, a LinearVehicle's 3 + 2
        `uniform`, `uniform` for delta)."""
        rng = np.random.Generator(np.random.PCG64(seed))
        lo, hi = (float(x) for x in np.asarray(params.idm.delta_range))
        incoming = int(params.spawn["incoming_destination"])
        s_noise, speed_noise, destination, delta = [], [], [], []
        behaviors = TrafficRows(env, params)
        for i in range(len(TRAFFIC)):
            s_noise.append(rng.normal())
            speed_noise.append(rng.normal())
            if i == 0 and incoming >= 0:
                destination.append(incoming)
            else:
                destination.append(EXITS.index(str(rng.choice(list(EXITS)))))
            behaviors.add(rng)
            delta.append(rng.uniform(low=lo, high=hi))
        f = float_dtype()
        return (jnp.asarray(np.array(s_noise), f), jnp.asarray(np.array(speed_noise), f),
            jnp.asarray(destination), jnp.asarray(np.array(delta), f), behaviors.stacked(),
        )  # fmt: skip

    def vehicles(self, env, params, s_noise, speed_noise, destination, delta,
                 behavior=None) -> Vehicles:  # fmt: skip
        """The vehicles of an episode from the traffic's standard-normal draws for s and
        speed (4,) each, destination indices into `EXITS` (4,), exponents (4,) and every
        slot's traffic model (None: IDM only)."""
        f = float_dtype()
        spec, k = env.spec, env.num_agents
        agents = AGENT_SPOTS[:k]
        spawn = [lane for lane, _ in agents] + [lane for lane, _ in TRAFFIC]
        spawn_lane = jnp.asarray([spec.lane_id(lane) for lane in spawn], jnp.int32)
        traffic_s = jnp.asarray([s for _, s in TRAFFIC], f) + s_noise * POSITION_DEVIATION
        s = jnp.concatenate([jnp.full(k, AGENT_S, f), traffic_s])
        traffic_speed = TRAFFIC_SPEED + speed_noise * SPEED_DEVIATION
        speed = jnp.concatenate([jnp.full(k, AGENT_SPEED, f), traffic_speed.astype(f)])
        # Agents face the lane's heading at 140 m (highway-env's ego), traffic at its s.
        heading_s = jnp.concatenate([jnp.full(k, AGENT_HEADING_S, f), traffic_s])
        heading = heading_at(params.lanes.take(spawn_lane), heading_s, env.bit_exact)
        agent_dest = [DESTINATIONS.index(d) for _, d in agents]
        dest = jnp.concatenate([jnp.asarray(agent_dest, jnp.int32), destination.astype(jnp.int32)])
        delta = jnp.concatenate([jnp.zeros(k, f), delta.astype(f)])
        return place_vehicles(env, params, spawn_lane, s, speed, heading, speed, delta, dest,
                              behavior=behavior)  # fmt: skip

    def rewards(self, env, v: Vehicles, action_ids, params) -> dict:
        """highway-env's reward terms about each controlled vehicle, (K,) each.

        Source: highway_env/envs/roundabout_env.py::RoundaboutEnv._rewards
        """
        from jaxhighway.network_env import is_on_road

        controlled = env.controlled
        dtype = v.speed.dtype
        on_road = is_on_road(params.lanes, v.position[controlled], v.lane_index[controlled],
                             env.bit_exact)  # fmt: skip
        speed_index = v.speed_index[controlled]
        if env.env_config.continuous_action:  # MDPVehicle.speed_to_index_default
            grid = jnp.asarray(DISCRETE_META_DEFAULTS["target_speeds"], dtype)
            speed_index = speed_to_index(v.speed[controlled], grid)
        return {
            "collision_reward": v.crashed[controlled].astype(dtype),
            "high_speed_reward": speed_index.astype(dtype) / SPEED_INDEX_SCALE,
            "lane_change_reward": ((action_ids == 0) | (action_ids == 2)).astype(dtype),
            "on_road_reward": on_road.astype(dtype),
        }

    def reward(self, components: dict, params) -> jax.Array:
        """Source: highway_env/envs/roundabout_env.py::RoundaboutEnv._reward"""
        w = params.reward_weights
        total = weighted_sum(w, components, REWARD_TERMS)
        low, high = w["collision_reward"], w["high_speed_reward"]
        total = jnp.where(params.normalize_reward, lmap(total, (low, high), (0, 1)), total)
        return total * components["on_road_reward"]

    def terminated(self, env, v: Vehicles, params) -> jax.Array:
        """Source: highway_env/envs/roundabout_env.py::RoundaboutEnv._is_terminated"""
        return v.crashed[env.controlled]


ROUNDABOUT = RoundaboutScenario()
