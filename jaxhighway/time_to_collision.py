"""TimeToCollision observation on the straight highway. Port of
highway_env/envs/common/observation.py::TimeToCollisionObservation and
highway_env/envs/common/finite_mdp.py::compute_ttc_grid (highway-env 1.12.1).

For each ego speed of the observer's MDP grid and each lane, the grid holds the predicted
collisions with every other vehicle in time bins of one env step: 1 where the observer,
driving at that speed, would reach the vehicle's position (a collision), 0.5 where it
would reach a point 5 m before or after it, 0 elsewhere. The observation is the 3 x 3
window around the observer's speed index and lane (lanes off the road read 1, the speed
axis is clamped at its ends): (3, 3, T) float32, axes (slower / same / faster, left /
current / right lane, time bin).
"""

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxhighway.constants import LENGTH
from jaxhighway.kinematics import heading_direction
from jaxhighway.lanes import local_coordinates
from jaxhighway.numerics import dot2
from jaxhighway.types import Vehicles
from jaxhighway.utils import not_zero

# (offset [m], cost): the other vehicle's centre, and 5 m (half the two lengths) either side.
COLLISION_POINTS = ((0.0, 1.0), (-LENGTH, 0.5), (LENGTH, 0.5))
WINDOW = 3  # speeds and lanes kept around the observer's


def time_bins(horizon: float, policy_frequency: float) -> int:
    """T = int(horizon / (1 / policy_frequency)), highway-env's grid depth."""
    return int(horizon / (1 / policy_frequency))


def connected_roads(spec, depth: int = 3) -> np.ndarray:
    """(D, D) bool: whether road j is "connected" to road i for an observer without a
    route (`RoadNetwork.is_connected_road(l_i, l_j, route=None, depth=3)`): the same road,
    a road ending where road i starts, or recursively one of those from the roads leaving
    road i's end, `depth` roads ahead. Host side, in `RoadSpec.roads` order.

    Source: highway_env/road/road.py::RoadNetwork.is_connected_road
    """
    return connected_road_layers(spec, depth)[depth]


def connected_road_layers(spec, depth: int = 3) -> np.ndarray:
    """(depth + 1, D, D) bool: `connected_roads` at each search depth 0..depth."""
    leads = roads_leaving_end(spec)
    roads = list(spec.roads)
    base = np.array([[b == a or b[1] == a[0] for b in roads] for a in roads], bool)
    layers = [base]
    for _ in range(depth):
        reached = (leads.astype(np.int32) @ layers[-1].astype(np.int32)) > 0
        layers.append(base | reached)
    return np.stack(layers)


def roads_leaving_end(spec) -> np.ndarray:
    """(D, D) bool: road j starts where road i ends (`graph[to_i]`)."""
    roads = list(spec.roads)
    return np.array([[b[0] == a[1] for b in roads] for a in roads], bool)


def connected_along_route(
    route_roads: Array, head: Array, road: Array, layers: Array, leads: Array
) -> Array:
    """(D,) bool: the roads "connected" to `road` for an observer following a route
    (`RoadNetwork.is_connected_road(lane, other, route, depth=3)`): where the route's
    head is the observer's road it is skipped, where it continues from the road's end the
    search follows it alone, elsewhere every road leaving the end is searched.

    Computed as a table over (route position, road) per depth, from the route's end back
    to its head (the recursion's states are (road, route suffix, depth)).

    Args:
        route_roads: (R,) int road ids of the route, -1 past its end.
        head: () int index of its current head (`Route.head`; R or more: empty).
        road: () int the observer's road.
        layers: (depth + 1, D, D) `connected_road_layers` (the empty-route results).
        leads: (D, D) `roads_leaving_end`.

    Source: highway_env/road/road.py::RoadNetwork.is_connected_road
    """
    depth = layers.shape[0] - 1
    length = route_roads.shape[0]
    base = layers[0]
    road_ids = jnp.arange(base.shape[0])
    leads_f = leads.astype(jnp.float32)
    previous = [base] * (length + 1)  # depth 0: the route is not read
    for d in range(1, depth + 1):
        current = [None] * length + [layers[d]]
        for h in reversed(range(length)):
            nonempty = route_roads[h] >= 0
            r = jnp.maximum(route_roads[h], 0)
            skip = nonempty & (road_ids == r)  # (D,) the route starts on this road
            follow = nonempty & leads[:, r]  # it continues from this road's end
            followed = base | previous[h + 1][r][None, :]
            searched = base | ((leads_f @ previous[h].astype(jnp.float32)) > 0)
            current[h] = jnp.where(
                skip[:, None], current[h + 1], jnp.where(follow[:, None], followed, searched)
            )
        previous = current
    table = jnp.stack(previous)  # (R + 1, D, D)
    return table[jnp.minimum(head, length), road]


def ttc_window(
    distance: Array,
    projected: Array,
    speed: Array,
    candidate: Array,
    target_lane: Array,
    speed_index: Array,
    lane: Array,
    road_lanes: Array,
    target_speeds: Array,
    bins: int,
    policy_frequency: float,
) -> Array:
    """The observer's 3 x 3 window of highway-env's TTC grid, (3, 3, bins) float32.

    Args:
        distance: (N,) [m] each vehicle's lane distance from the observer (on its lane).
        projected: (N,) [m/s] each vehicle's speed along the observer's heading.
        speed: (N,) [m/s] each vehicle's speed (one at exactly the ego speed is skipped).
        candidate: (N,) bool, the vehicles that count (not the observer; on a connected
            road; present).
        target_lane: (N,) int, the grid lane each marks, -1 for every lane (a road with
            another lane count).
        speed_index, lane: () the observer's MDP speed index and lane id on its road.
        road_lanes: () lanes of the first controlled vehicle's road (the grid's width).
        target_speeds: (V,) [m/s]; bins: T; policy_frequency: [Hz] (a bin is one step).
    """
    f = speed.dtype
    num_speeds = target_speeds.shape[0]
    quantization = 1 / policy_frequency  # highway-env's float, divided by below
    # The three ego speeds of the window (the speed axis clamped at both ends).
    rows = jnp.clip(speed_index + jnp.arange(WINDOW) - WINDOW // 2, 0, num_speeds - 1)
    ego_speed = target_speeds[rows].astype(f)  # (3,)
    valid = candidate[None, :] & (ego_speed[:, None] != speed[None, :])  # (3, N)
    closing = not_zero(ego_speed[:, None] - projected[None, :])  # (3, N)
    time = jnp.arange(bins, dtype=f)
    marks = jnp.zeros((WINDOW, speed.shape[0], bins), f)
    for offset, cost in COLLISION_POINTS:
        ttc = (distance[None, :] + offset) / closing  # (3, N)
        scaled = ttc / quantization
        hit = valid & (ttc >= 0)
        # int() and ceil() of the scaled ttc, compared as floats (no int overflow).
        on_bin = (jnp.floor(scaled)[..., None] == time) | (jnp.ceil(scaled)[..., None] == time)
        marks = jnp.maximum(marks, jnp.where(hit[..., None] & on_bin, cost, 0.0).astype(f))
    # The three lanes of the window; lanes off the grid read 1 (certain collision).
    lanes = lane + jnp.arange(WINDOW) - WINDOW // 2  # (3,)
    marked = (target_lane[None, :] == lanes[:, None]) | (target_lane[None, :] < 0)  # (3, N)
    grid = jnp.max(jnp.where(marked[None, :, :, None], marks[:, None], 0.0), axis=2)
    on_grid = (lanes >= 0) & (lanes < road_lanes)
    return jnp.where(on_grid[None, :, None], grid, 1.0).astype(jnp.float32)


def observe_ttc(
    vehicles: Vehicles,
    observer: Array,
    target_speeds: Array,
    lanes_count: int,
    bins: int,
    policy_frequency: float,
    exact: bool = False,
) -> Array:
    """TimeToCollision observation of one observer on the highway, (3, 3, bins) float32.

    Args:
        vehicles: the state (lane ids on the single road, lanes along +x from x = 0).
        observer: () int slot of the observing MDP vehicle.
        target_speeds: (V,) its speed grid [m/s].
        lanes_count: lanes of the road.
        bins: time bins T (`time_bins`).
        policy_frequency: [Hz]; a bin lasts 1 / policy_frequency s.
        exact: NumPy's rounding of the heading dot product (`jaxhighway.numerics`).

    On the straight road every vehicle is on the observer's road with as many lanes, so
    each prediction marks the other vehicle's own lane only.

    Source: highway_env/envs/common/finite_mdp.py::compute_ttc_grid,
    envs/common/observation.py::TimeToCollisionObservation.observe
    """
    v = vehicles
    direction = heading_direction(v.heading, exact)
    # s on the observer's lane is x (the lanes start at x = 0 along +x).
    distance = v.position[:, 0] - v.position[observer, 0]
    d_obs = direction[observer]
    projected = v.speed * dot2(direction[:, 0], direction[:, 1], d_obs[0], d_obs[1], exact)
    others = jnp.arange(v.speed.shape[0]) != observer
    return ttc_window(
        distance, projected, v.speed, others, v.lane_index, v.speed_index[observer],
        v.lane_index[observer], lanes_count, target_speeds, bins, policy_frequency,
    )  # fmt: skip


def observe_ttc_network(
    vehicles: Vehicles,
    observer: Array,
    first_agent: int,
    lanes,
    topo,
    connected: Array,
    target_speeds: Array,
    bins: int,
    policy_frequency: float,
    exact: bool = False,
) -> Array:
    """TimeToCollision observation of one observer on a road network, (3, 3, bins)
    float32: vehicles count on the roads `connected` to the observer's (its road, a road
    ending where it starts, or such roads up to 3 roads ahead, along its route where it
    has one: `connected_roads`, `connected_along_route`); a vehicle on a road with as many
    lanes as the observer's marks its own lane id, one on another road every lane; the
    grid is as wide as the first controlled vehicle's road.

    Args:
        vehicles, observer, target_speeds, bins, policy_frequency, exact: as `observe_ttc`.
        first_agent: slot of the first controlled vehicle (highway-env's `env.vehicle`).
        lanes: the `LaneTable`; topo: the `RoadTopology`.
        connected: (D,) bool, the roads connected to the observer's.

    Source: highway_env/envs/common/finite_mdp.py::compute_ttc_grid
    """
    v = vehicles
    own = jax.tree.map(lambda a: a[v.lane_index[observer]], lanes)
    s, _ = local_coordinates(own, v.position, exact)
    direction = heading_direction(v.heading, exact)
    d_obs = direction[observer]
    projected = v.speed * dot2(direction[:, 0], direction[:, 1], d_obs[0], d_obs[1], exact)
    road = topo.road[v.lane_index]  # (N,)
    count = topo.road_count[road]
    candidate = (jnp.arange(v.speed.shape[0]) != observer) & connected[road]
    if v.present is not None:
        candidate = candidate & v.present
    target_lane = jnp.where(count == count[observer], topo.lane_local[v.lane_index], -1)
    return ttc_window(
        s - s[observer], projected, v.speed, candidate, target_lane, v.speed_index[observer],
        topo.lane_local[v.lane_index[observer]], count[first_agent], target_speeds, bins,
        policy_frequency,
    )  # fmt: skip
