"""roundabout-generic-v0 and roundabout-generic-v1: roundabout-v0 with a configurable
ring and traffic count. Port of highway_env/envs/roundabout_env.py::RoundaboutGenericEnv
and ConnectedLaneRoundaboutGenericEnv (highway-env 1.12.1).

The ring has `roundabout_lanes` concentric lanes of radius `roundabout_radius` + 4 i
(the same eight sectors as roundabout-v0); each access road is a straight lane and a sine
lane that meets the outer ring exactly (dev = max(100, 2 r_out + 40), access = dev + 40,
each sine's amplitude and pulsation from its gap). The ego (an MDPVehicle 2.5 m before the
end of ("ser", "ses", 0), 8 m/s, facing the lane, speeds [0, 8, 16]) plans its route to
"nxs". Then `vehicles_count` IDM vehicles, each placed with up to 10 tries: a road
uniform among seven (two ring sectors on the west-south and the east-north, the east,
north and west entries), a lane uniform on it, s ~ U(5, max(5, length - 5)), kept if at
least 7 m from every point already taken (the ego's included); speed 14 + 2 N(0, 1) m/s,
a destination uniform among ("exr", "sxr", "nxr", "wxr") (or
`incoming_vehicle_destination`, clipped to 3, for every vehicle), `randomize_behavior`'s
delta. A vehicle whose 10 tries all fail is left out (an absent slot, `Vehicles.present`).

Reward and termination as roundabout-v0's; truncated at `duration` (17 s).

Multi-agent (jaxhighway's extension): `controlled_vehicles` K <= 4 MDP vehicles 2.5 m
before the end of the south, north, west and east entry straights, each routed to the
exit opposite its entry; their spots count as taken for the traffic's tries.
"""

import jax
import jax.numpy as jnp
import numpy as np

from jaxhighway.config import _fail, _int, _is_int, _real
from jaxhighway.lanes import heading_at, position_at
from jaxhighway.network import (
    CONTINUOUS,
    NONE,
    STRIPED,
    CircularLane,
    RoadNetwork,
    SineLane,
    StraightLane,
)
from jaxhighway.scenarios.placement import (
    TrafficRows,
    place_in_turn,
    place_vehicles,
    traffic_behaviors,
)
from jaxhighway.scenarios.roundabout import AGENT_SPEED, AGENT_SPOTS, RoundaboutScenario
from jaxhighway.types import Vehicles
from jaxhighway.utils import float_dtype

GENERIC_DEFAULTS = {
    "roundabout_radius": 20,
    "roundabout_lanes": 2,
    "vehicles_count": 5,
    "duration": 17,
}
EXITS = ("exr", "sxr", "nxr", "wxr")
SPAWN_ROADS = (("we", "sx"), ("sx", "se"), ("ee", "nx"), ("nx", "ne"), ("eer", "ees"),
               ("ner", "nes"), ("wer", "wes"))  # fmt: skip
TRIES, SAFE_DISTANCE = 10, 7.0  # [-], [m]
S_MARGIN = 5.0  # s ~ U(5, max(5, length - 5)) [m]
SPEED, SPEED_DEVIATION = 14.0, 2.0  # [m/s]
AGENT_END_GAP = 2.5  # agents start this far before the end of their entry straight [m]
MAX_LANES, MAX_TRAFFIC = 8, 100
ALPHA = 24  # [deg]


def make_road(cfg: dict) -> RoadNetwork:
    """Source: highway_env/envs/roundabout_env.py::RoundaboutGenericEnv._make_road"""
    center, radius, num_lanes = [0, 0], cfg["roundabout_radius"], int(cfg["roundabout_lanes"])
    alpha = ALPHA
    net = RoadNetwork()
    radii = [radius + (4 * i) for i in range(num_lanes)]
    n, c, s = NONE, CONTINUOUS, STRIPED
    nodes = ["se", "ex", "ee", "nx", "ne", "wx", "we", "sx", "se"]
    angles = [(90 - alpha, alpha), (alpha, -alpha), (-alpha, -90 + alpha),
              (-90 + alpha, -90 - alpha), (-90 - alpha, -180 + alpha),
              (-180 + alpha, -180 - alpha), (180 - alpha, 90 + alpha),
              (90 + alpha, 90 - alpha)]  # fmt: skip
    for lane in range(num_lanes):
        if num_lanes == 1:
            line_types = [c, c]
        elif lane == 0:
            line_types = [c, s]
        elif lane == num_lanes - 1:
            line_types = [n, c]
        else:
            line_types = [n, s]
        for i in range(8):
            net.add_lane(nodes[i], nodes[i + 1], CircularLane(
                center, radii[lane], np.deg2rad(angles[i][0]), np.deg2rad(angles[i][1]),
                clockwise=False, line_types=line_types))  # fmt: skip
    outer_radius = radii[-1]

    def pt(angle_deg: float) -> list[float]:
        rad = np.deg2rad(angle_deg)
        return [outer_radius * np.cos(rad), outer_radius * np.sin(rad)]

    p_se, p_ex, p_ee, p_nx = pt(90 - alpha), pt(alpha), pt(-alpha), pt(-90 + alpha)
    p_ne, p_wx, p_we, p_sx = pt(-90 - alpha), pt(-180 + alpha), pt(180 - alpha), pt(90 + alpha)
    dev = max(100.0, 2 * outer_radius + 40.0)
    access = dev + 40.0
    # South entry and exit
    dy = dev / 2 - p_se[1]
    a = (p_se[0] - 2) / 2
    w = np.pi / dy
    net.add_lane("ser", "ses", StraightLane([2, access], [2, dev / 2], line_types=(s, c)))
    net.add_lane("ses", "se", SineLane([2 + a, dev / 2], [2 + a, p_se[1]], a, w, -np.pi / 2,
                                       line_types=(c, c)))  # fmt: skip
    dy = dev / 2 - p_sx[1]
    a = (p_sx[0] + 2) / 2
    w = np.pi / dy
    net.add_lane("sx", "sxs", SineLane([p_sx[0] - a, p_sx[1]], [p_sx[0] - a, dev / 2], a, w,
                                       -np.pi / 2, line_types=(c, c)))  # fmt: skip
    net.add_lane("sxs", "sxr", StraightLane([-2, dev / 2], [-2, access], line_types=(n, c)))
    # East entry and exit
    dx = dev / 2 - p_ee[0]
    a = (-2 - p_ee[1]) / 2
    w = np.pi / dx
    net.add_lane("eer", "ees", StraightLane([access, -2], [dev / 2, -2], line_types=(s, c)))
    net.add_lane("ees", "ee", SineLane([dev / 2, -2 - a], [p_ee[0], -2 - a], a, w, -np.pi / 2,
                                       line_types=(c, c)))  # fmt: skip
    dx = dev / 2 - p_ex[0]
    a = (2 - p_ex[1]) / 2
    w = np.pi / dx
    net.add_lane("ex", "exs", SineLane([p_ex[0], p_ex[1] + a], [dev / 2, p_ex[1] + a], a, w,
                                       -np.pi / 2, line_types=(c, c)))  # fmt: skip
    net.add_lane("exs", "exr", StraightLane([dev / 2, 2], [access, 2], line_types=(n, c)))
    # North entry and exit
    dy = p_ne[1] - (-dev / 2)
    a = (-2 - p_ne[0]) / 2
    w = np.pi / dy
    net.add_lane("ner", "nes", StraightLane([-2, -access], [-2, -dev / 2], line_types=(s, c)))
    net.add_lane("nes", "ne", SineLane([-2 - a, -dev / 2], [-2 - a, p_ne[1]], a, w, -np.pi / 2,
                                       line_types=(c, c)))  # fmt: skip
    dy = p_nx[1] - (-dev / 2)
    a = (2 - p_nx[0]) / 2
    w = np.pi / dy
    net.add_lane("nx", "nxs", SineLane([p_nx[0] + a, p_nx[1]], [p_nx[0] + a, -dev / 2], a, w,
                                       -np.pi / 2, line_types=(c, c)))  # fmt: skip
    net.add_lane("nxs", "nxr", StraightLane([2, -dev / 2], [2, -access], line_types=(n, c)))
    # West entry and exit
    dx = p_we[0] - (-dev / 2)
    a = (p_we[1] - 2) / 2
    w = np.pi / dx
    net.add_lane("wer", "wes", StraightLane([-access, 2], [-dev / 2, 2], line_types=(s, c)))
    net.add_lane("wes", "we", SineLane([-dev / 2, 2 + a], [p_we[0], 2 + a], a, w, -np.pi / 2,
                                       line_types=(c, c)))  # fmt: skip
    dx = p_wx[0] - (-dev / 2)
    a = (p_wx[1] + 2) / 2
    w = np.pi / dx
    net.add_lane("wx", "wxs", SineLane([p_wx[0], p_wx[1] - a], [-dev / 2, p_wx[1] - a], a, w,
                                       -np.pi / 2, line_types=(c, c)))  # fmt: skip
    net.add_lane("wxs", "wxr", StraightLane([-dev / 2, -2], [-access, -2], line_types=(n, c)))
    return net


class RoundaboutGenericScenario(RoundaboutScenario):
    name = "roundabout-generic"
    ids = ("roundabout-generic-v0", "roundabout-generic-v1")
    partial_spawn = True  # a traffic vehicle may find no spot: absent slots
    destinations = EXITS + tuple(d for _, d in AGENT_SPOTS)

    def default_config(self, env_id: str) -> dict:
        base = "roundabout-v1" if env_id.endswith("v1") else "roundabout-v0"
        cfg = super().default_config(base)
        cfg.update(GENERIC_DEFAULTS)
        return cfg

    def validate(self, cfg: dict) -> None:
        _int(cfg, "roundabout_lanes", 1, MAX_LANES)
        _real(cfg, "roundabout_radius", positive=True)
        _int(cfg, "vehicles_count", 0, MAX_TRAFFIC)
        super().validate(cfg)

    def validate_destination(self, cfg: dict) -> None:
        """highway-env clips `incoming_vehicle_destination` to the last exit."""
        dest = cfg["incoming_vehicle_destination"]
        if dest is not None:
            if not (_is_int(dest) and dest >= 0):
                _fail("config", "incoming_vehicle_destination", dest,
                      f"it must be None (random) or an int >= 0 indexing {list(EXITS)} "
                      "(clipped to the last)")  # fmt: skip
            cfg["incoming_vehicle_destination"] = min(int(dest), len(EXITS) - 1)

    def road(self, cfg: dict) -> RoadNetwork:
        return make_road(cfg)

    def traffic_slots(self, cfg: dict) -> int:
        return int(cfg["vehicles_count"])

    def spawn_tables(self, env) -> tuple[np.ndarray, np.ndarray]:
        """(lane ids (7, max lanes), lane count (7,)) of the spawn roads."""
        counts = np.array([sum(1 for f, t, _ in env.spec.names if (f, t) == road)
                           for road in SPAWN_ROADS])  # fmt: skip
        ids = np.zeros((len(SPAWN_ROADS), counts.max()), np.int32)
        for r, (f, t) in enumerate(SPAWN_ROADS):
            for i in range(counts[r]):
                ids[r, i] = env.spec.lane_id((f, t, i))
        return ids, counts

    def agents(self, env, params) -> tuple[jax.Array, jax.Array]:
        """The controlled vehicles' (spawn lane ids (K,), s (K,) [m])."""
        f = float_dtype()
        lane = jnp.asarray([env.spec.lane_id(lane) for lane, _ in AGENT_SPOTS[: env.num_agents]])
        s = params.lanes.length[lane].astype(f) - AGENT_END_GAP
        return lane.astype(jnp.int32), s

    # ----------------------------------------------------------------- AbstractEnv hooks
    def spawn(self, key, params, env) -> Vehicles:
        """Sample highway-env's spawn (`RoundaboutGenericEnv._make_vehicles`) on device:
        every try's road, lane and s drawn at once, the first clear try of each vehicle
        in turn."""
        f, exact = float_dtype(), env.bit_exact
        m = env.env_config.vehicles_count
        ids, counts = (jnp.asarray(a) for a in self.spawn_tables(env))
        keys = jax.random.split(key, 6)
        road = jax.random.randint(keys[0], (m, TRIES), 0, len(SPAWN_ROADS))
        lane = ids[road, jax.random.randint(keys[1], (m, TRIES), 0, counts[road])]
        length = params.lanes.length[lane].astype(f)
        s = jax.random.uniform(keys[2], (m, TRIES), f, S_MARGIN,
                               jnp.maximum(S_MARGIN, length - S_MARGIN))  # fmt: skip
        point = position_at(params.lanes.take(lane.ravel()), s.ravel(), jnp.zeros(m * TRIES, f),
                            exact).reshape(m, TRIES, 2)  # fmt: skip
        agent_lane, agent_s = self.agents(env, params)
        fixed = position_at(params.lanes.take(agent_lane), agent_s, jnp.zeros_like(agent_s), exact)

        def clash(a, b):
            d = a[:, None, :] - b[None, :, :]
            return jnp.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) < SAFE_DISTANCE

        first, placed = place_in_turn(point, fixed, clash)
        pick = jax.tree.map(lambda a: jnp.take_along_axis(a, first[:, None], 1)[:, 0], (lane, s))
        speed = SPEED + jax.random.normal(keys[3], (m,), f) * SPEED_DEVIATION
        destination = jax.random.randint(keys[4], (m,), 0, len(EXITS))
        configured = params.spawn["incoming_destination"]
        destination = jnp.where(configured >= 0, configured, destination)
        lo, hi = params.idm.delta_range[0], params.idm.delta_range[1]
        delta = jax.random.uniform(keys[5], (m,), f, lo, hi)
        behavior = traffic_behaviors(key, env, params)
        return self.vehicles(env, params, *pick, speed, destination, delta, placed, behavior)

    def seed_draws(self, env, params, seed: int) -> tuple:
        """`vehicles`'s draws (after params) of highway-env's `reset(seed=seed)`, replayed on
        the host (for each traffic vehicle, up to 10 tries of `integers(0, 7)`,
        `integers(0, lanes)` and `uniform(5, max(5, length - 5))`; once a try is clear,
        `normal()` for the speed, `integers(0, 4)` for the destination unless configured,
        a LinearVehicle's 3 + 2 `uniform`, `uniform` for delta), with highway-env's lane
        geometry in float64."""
        rng = np.random.Generator(np.random.PCG64(seed))
        net = make_road(env.config)
        lo, hi = (float(x) for x in np.asarray(params.idm.delta_range))
        configured = int(params.spawn["incoming_destination"])
        points = []
        for lane_index, _ in AGENT_SPOTS[: env.num_agents]:
            lane = net.get_lane(lane_index)
            points.append(lane.position(lane.length - AGENT_END_GAP, 0.0))
        rows = []  # (lane id, s, speed, destination, delta, placed)
        behaviors = TrafficRows(env, params)
        for _ in range(env.env_config.vehicles_count):
            for _ in range(TRIES):
                f_, t_ = SPAWN_ROADS[rng.integers(0, len(SPAWN_ROADS))]
                lane_index = (f_, t_, int(rng.integers(0, len(net.graph[f_][t_]))))
                lane = net.get_lane(lane_index)
                s = rng.uniform(S_MARGIN, max(S_MARGIN, lane.length - S_MARGIN))
                point = lane.position(s, 0.0)
                if all(np.linalg.norm(point - p) >= SAFE_DISTANCE for p in points):
                    speed = SPEED + rng.normal() * SPEED_DEVIATION
                    dest = configured if configured >= 0 else int(rng.integers(0, len(EXITS)))
                    behaviors.add(rng)
                    delta = rng.uniform(low=lo, high=hi)
                    rows.append((env.spec.lane_id(lane_index), s, speed, dest, delta, True))
                    points.append(point)
                    break
            else:
                rows.append((0, 0.0, 0.0, 0, 0.0, False))
                behaviors.add()
        lane_id, s, speed, dest, delta, placed = ([row[c] for row in rows] for c in range(6))
        f = float_dtype()
        return (jnp.asarray(lane_id, jnp.int32), jnp.asarray(np.array(s), f),
            jnp.asarray(np.array(speed), f), jnp.asarray(dest, jnp.int32),
            jnp.asarray(np.array(delta), f), jnp.asarray(placed, bool), behaviors.stacked(),
        )  # fmt: skip

    def vehicles(self, env, params, traffic_lane, traffic_s, traffic_speed, destination, delta,
                 placed, behavior=None) -> Vehicles:  # fmt: skip
        """The vehicles of an episode from the traffic's spawn lane ids (M,), s (M,) [m],
        speeds (M,) [m/s], destination indices into `EXITS` (M,), exponents (M,) and
        whether each was placed (M,) and every slot's traffic model (None: IDM only); the
        placed ones first, the absent slots last."""
        f = float_dtype()
        k = env.num_agents
        agent_lane, agent_s = self.agents(env, params)
        spawn_lane = jnp.concatenate([agent_lane, traffic_lane.astype(jnp.int32)])
        s = jnp.concatenate([agent_s, traffic_s.astype(f)])
        speed = jnp.concatenate([jnp.full(k, AGENT_SPEED, f), traffic_speed.astype(f)])
        agent_dest = [self.destinations.index(d) for _, d in AGENT_SPOTS[:k]]
        dest = jnp.concatenate([jnp.asarray(agent_dest, jnp.int32), destination.astype(jnp.int32)])
        delta = jnp.concatenate([jnp.zeros(k, f), delta.astype(f)])
        present = jnp.concatenate([jnp.ones(k, bool), placed])
        heading = heading_at(params.lanes.take(spawn_lane), s, env.bit_exact)
        return place_vehicles(env, params, spawn_lane, s, speed, heading, speed, delta, dest,
                              present, behavior)  # fmt: skip


ROUNDABOUT_GENERIC = RoundaboutGenericScenario()
