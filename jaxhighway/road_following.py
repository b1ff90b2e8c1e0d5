"""The road graph on device and how vehicles continue along it: the padded topology of a
`RoadSpec` (side lanes, roads, continuations, neighbour search lists) and the lane a
vehicle follows once its lane ends, with or without a route. Port of
highway_env/road/road.py::RoadNetwork.next_lane/next_lane_given_next_road and
vehicle/controller.py::ControlledVehicle.follow_road (highway-env 1.12.1).
"""

import jax.numpy as jnp
import numpy as np
from flax import struct
from jax import Array

from jaxhighway.lanes import (
    LaneTable,
    after_end,
    distance,
    first_argmin,
    local_coordinates,
    position_at,
)
from jaxhighway.network import RoadSpec
from jaxhighway.routes import Route


@struct.dataclass
class RoadTopology:
    """Static topology of `RoadSpec` as padded int arrays (-1 padded), device constants.

    Attributes:
        left, right: (L,) side lanes.
        road: (L,) road id of each lane (`RoadSpec.roads` order).
        lane_local: (L,) each lane's id on its road (highway-env's third index).
        road_from, road_to: (D,) node ids of each road's ends.
        road_lanes: (D, W) lane ids of each road.
        road_count: (D,) number of lanes of each road.
        next_lanes: (L, C) candidate continuations (`RoadSpec.next_lanes`).
        search_lanes, search_offsets: (L, S) lanes searched for neighbours (static, NumPy)
            and the offset [m] added to their longitudinal coordinate (the lane itself
            first; connected segments too with `neighbour_vehicles_connected_lanes`).
    """

    left: Array
    right: Array
    road: Array
    lane_local: Array
    road_from: Array
    road_to: Array
    road_lanes: Array
    road_count: Array
    next_lanes: Array
    search_lanes: Array
    search_offsets: Array


def topology(spec: RoadSpec, connected_lanes: bool, dtype) -> RoadTopology:
    """The padded arrays of a road's topology."""

    def padded(rows, fill, dt):
        width = max(1, max(len(r) for r in rows))
        return np.array([list(r) + [fill] * (width - len(r)) for r in rows], dt)

    roads = spec.roads
    road_of = {road: k for k, road in enumerate(roads)}
    nodes = {node: k for k, node in enumerate(dict.fromkeys(n for road in roads for n in road))}
    lanes_of = [[k for k, (f, t, _) in enumerate(spec.names) if (f, t) == road] for road in roads]
    search = spec.connected if connected_lanes else tuple(c[:1] for c in spec.connected)
    return RoadTopology(
        left=jnp.asarray(spec.left, jnp.int32),
        right=jnp.asarray(spec.right, jnp.int32),
        road=jnp.asarray([road_of[(f, t)] for f, t, _ in spec.names], jnp.int32),
        lane_local=jnp.asarray([i for _, _, i in spec.names], jnp.int32),
        road_from=jnp.asarray([nodes[f] for f, _ in roads], jnp.int32),
        road_to=jnp.asarray([nodes[t] for _, t in roads], jnp.int32),
        road_lanes=jnp.asarray(padded(lanes_of, -1, np.int32)),
        road_count=jnp.asarray([len(lanes) for lanes in lanes_of], jnp.int32),
        next_lanes=jnp.asarray(padded(spec.next_lanes, -1, np.int32)),
        search_lanes=padded([[lane for lane, _ in c] for c in search], -1, np.int32),
        search_offsets=jnp.asarray(
            padded([[off for _, off in c] for c in search], 0.0, np.float64), dtype
        ),  # fmt: skip
    )


def next_lane(
    lanes: LaneTable, topo: RoadTopology, lane: Array, position: Array, exact: bool,
    route: Route | None = None,
) -> tuple[Array, Route | None]:  # fmt: skip
    """The lane to follow after `lane` (..., int), from positions (..., 2) [m], and the
    route with its finished head popped.

    With a route whose head (after popping `lane`'s road) starts where `lane` ends: that
    road, on the route's lane id or `lane`'s own where it has as many lanes, else on its
    lane closest (`distance`) to the vehicle projected on `lane`'s centre. Otherwise the
    closest of the candidate continuations, first on ties; `lane` itself where no road
    leaves its end.

    Source: highway_env/road/road.py::RoadNetwork.next_lane, next_lane_given_next_road
    """
    rows = lanes.take(lane)
    s, _ = local_coordinates(rows, position, exact)
    return _next_lane(lanes, topo, lane, rows, s, exact, route)


def _closest_of(lanes, candidates, point, exact) -> Array:
    """The candidate lane (..., C; -1 padded) closest to `point` (..., 2), first on ties."""
    cand = lanes.take(jnp.maximum(candidates, 0))
    cs, cr = local_coordinates(cand, point[..., None, :], exact)
    dist = jnp.where(candidates >= 0, distance(cand, cs, cr), jnp.inf)
    return jnp.take_along_axis(candidates, first_argmin(dist)[..., None], -1)[..., 0]


def _next_lane(lanes, topo, lane, rows, s, exact, route):
    """`next_lane` from the lanes' rows and the vehicles' s on them."""
    projected = position_at(rows, s, jnp.zeros_like(s), exact)
    candidates = topo.next_lanes[lane]  # (..., C)
    best = _closest_of(lanes, candidates, projected, exact)
    free = jnp.where(candidates[..., 0] >= 0, best, lane).astype(jnp.int32)
    if route is None:
        return free, None
    road = topo.road[lane]
    head_road, _, nonempty = route.at_head()
    route = route.replace(head=route.head + (nonempty & (head_road == road)).astype(jnp.int32))
    next_road, next_id, nonempty = route.at_head()
    next_road = jnp.maximum(next_road, 0)
    follows = nonempty & (topo.road_from[next_road] == topo.road_to[road])
    road_lanes = topo.road_lanes[next_road]  # (..., W)
    local = jnp.where(next_id >= 0, next_id, topo.lane_local[lane])
    local = jnp.clip(local, 0, road_lanes.shape[-1] - 1)
    same_lane = jnp.take_along_axis(road_lanes, local[..., None], -1)[..., 0]
    same_count = topo.road_count[next_road] == topo.road_count[road]
    routed = jnp.where(same_count, same_lane, _closest_of(lanes, road_lanes, projected, exact))
    return jnp.where(follows, routed, free).astype(jnp.int32), route


def follow_road(
    lanes: LaneTable, topo: RoadTopology, target: Array, position: Array, exact: bool,
    route: Route | None = None,
) -> tuple[Array, Route | None]:  # fmt: skip
    """Targets switched to their continuation once past their end (..., int), and the
    routes popped where they were.

    Source: highway_env/vehicle/controller.py::ControlledVehicle.follow_road
    """
    rows = lanes.take(target)
    s, _ = local_coordinates(rows, position, exact)
    ended = after_end(rows, s)
    new, popped = _next_lane(lanes, topo, target, rows, s, exact, route)
    if route is not None:
        route = route.replace(head=jnp.where(ended, popped.head, route.head))
    return jnp.where(ended, new, target), route
