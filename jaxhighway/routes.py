"""Planned routes: highway-env's `vehicle.route` lists as fixed-shape arrays. Port of
highway_env/road/road.py::RoadNetwork.bfs_paths/shortest_path and vehicle/controller.py::
ControlledVehicle.plan_route_to (highway-env 1.12.1).

A route is a list of roads (from, to, id) the vehicle means to drive, the first with the
lane id the vehicle was on when it planned, the others with id None. Only `next_lane` pops
it (once the vehicle has finished its head road), so it is stored whole, with a pointer to
its current head. Routes are planned on the host, for every lane a vehicle may start on and
every destination a scenario draws, and gathered on device at reset.
"""

import jax.numpy as jnp
import numpy as np
from flax import struct
from jax import Array

from jaxhighway.lanes import LaneTable, position_at
from jaxhighway.network import RoadSpec
from jaxhighway.numerics import dot2

NO_ID = -1  # highway-env's None lane id


@struct.dataclass
class Route:
    """The routes of N vehicles, R elements at most.

    Attributes:
        roads: (N, R) int32 road ids (`RoadSpec.roads` order), -1 past the route's end.
        lane_ids: (N, R) int32 lane id on each road (highway-env's third index), -1 for
            None.
        head: (N,) int32 index of the current `route[0]`; the elements before it are
            popped, and the route is empty (falsy) once no road is left at or after it.
    """

    roads: Array
    lane_ids: Array
    head: Array

    def at_head(self) -> tuple[Array, Array, Array]:
        """(road, lane id, non-empty) of `route[0]`, (N,) each."""
        length = self.roads.shape[-1]
        h = jnp.minimum(self.head, length - 1)[..., None]
        road = jnp.take_along_axis(self.roads, h, -1)[..., 0]
        lane_id = jnp.take_along_axis(self.lane_ids, h, -1)[..., 0]
        return road, lane_id, (self.head < length) & (road >= 0)

    def last(self) -> tuple[Array, Array, Array]:
        """(road, lane id, non-empty) of `route[-1]`, (N,) each."""
        count = jnp.sum(self.roads >= 0, axis=-1)
        i = jnp.maximum(count - 1, 0)[..., None]
        road = jnp.take_along_axis(self.roads, i, -1)[..., 0]
        lane_id = jnp.take_along_axis(self.lane_ids, i, -1)[..., 0]
        return road, lane_id, self.head < count


def shortest_path(spec: RoadSpec, start: str, goal: str) -> list[str]:
    """The first path of highway-env's breadth-first search: fewest roads, children in
    sorted order, no node twice; [] when `start` has no outgoing road or none leads to
    `goal`.

    Source: highway_env/road/road.py::RoadNetwork.bfs_paths, shortest_path
    """
    graph = spec.graph
    queue = [(start, [start])]
    while queue:
        node, path = queue.pop(0)
        if node not in graph:
            return []
        for nxt in sorted(key for key in graph[node] if key not in path):
            if nxt == goal:
                return path + [nxt]
            if nxt in graph:
                queue.append((nxt, path + [nxt]))
    return []


def plan_route(spec: RoadSpec, lane: int, destination: str) -> list[tuple[int, int]]:
    """(road id, lane id or -1) of each element of the route that a vehicle on lane `lane`
    plans to `destination`: its lane, then the roads of the shortest path from its lane's
    end node (just its lane when there is none).

    Source: highway_env/vehicle/controller.py::ControlledVehicle.plan_route_to
    """
    f, t, i = spec.names[lane]
    path = shortest_path(spec, t, destination)
    road_of = {road: k for k, road in enumerate(spec.roads)}
    route = [(road_of[(f, t)], i)]
    route += [(road_of[(path[k], path[k + 1])], NO_ID) for k in range(len(path) - 1)]
    return route


@struct.dataclass
class RouteTable:
    """Routes planned from every lane to every destination of a scenario.

    Attributes:
        roads, lane_ids: (L, D, R) int32, as in `Route`, for a vehicle whose closest lane
            is l planning to destination d.
    """

    roads: Array
    lane_ids: Array

    def plan(self, lane: Array, destination: Array) -> Route:
        """The routes of vehicles on lanes `lane` (N,) to destinations `destination` (N,)
        (indices into the table's destinations; -1: no route, an empty one)."""
        d = jnp.maximum(destination, 0)
        planned = (destination >= 0)[..., None]
        return Route(
            roads=jnp.where(planned, self.roads[lane, d], -1),
            lane_ids=jnp.where(planned, self.lane_ids[lane, d], NO_ID),
            head=jnp.zeros(lane.shape, jnp.int32),
        )


def route_table(spec: RoadSpec, destinations: tuple[str, ...]) -> RouteTable:
    """`plan_route` for every lane and destination, padded to the longest route."""
    plans = [[plan_route(spec, lane, d) for d in destinations] for lane in range(spec.num_lanes)]
    length = max(len(p) for row in plans for p in row)
    roads = np.full((spec.num_lanes, len(destinations), length), -1, np.int32)
    ids = np.full_like(roads, NO_ID)
    for lane, row in enumerate(plans):
        for d, plan in enumerate(row):
            for k, (road, lane_id) in enumerate(plan):
                roads[lane, d, k], ids[lane, d, k] = road, lane_id
    return RouteTable(roads=jnp.asarray(roads), lane_ids=jnp.asarray(ids))


def route_from_lists(
    roads: tuple[tuple[str, str], ...], routes: list[list[tuple]], length: int
) -> Route:
    """The `Route` of highway-env route lists [(from, to, id or None), ...] (one per
    vehicle, popped elements gone) on a network whose roads are `roads` (`RoadSpec.roads`),
    padded to `length` elements, heads at 0."""
    road_of = {road: k for k, road in enumerate(roads)}
    table = np.full((len(routes), length), -1, np.int32)
    ids = np.full_like(table, NO_ID)
    for n, route in enumerate(routes):
        if len(route) > length:
            raise ValueError(f"route {route} is longer than {length} elements")
        for k, (f, t, i) in enumerate(route):
            table[n, k] = road_of[(f, t)]
            ids[n, k] = NO_ID if i is None else int(i)
    return Route(
        roads=jnp.asarray(table),
        lane_ids=jnp.asarray(ids),
        head=jnp.zeros(len(routes), jnp.int32),
    )


def destination_direction(
    route: Route, road_lanes: Array, lanes: LaneTable, position: Array, exact: bool
) -> Array:
    """Unit vectors (N, 2) from the vehicles to the end of their route's last lane (lane 0
    of a road without an id), 0 where the route is empty or ends at the vehicle.

    Args:
        route: the vehicles' routes.
        road_lanes: (D, W) lane ids of each road (`RoadTopology.road_lanes`).
        lanes: the lane table.
        position: (N, 2) [m].
        exact: NumPy's rounding of the norm (see `jaxhighway.numerics`).

    Source: highway_env/vehicle/kinematics.py::Vehicle.destination, destination_direction
    """
    road, lane_id, nonempty = route.last()
    lane = road_lanes[jnp.maximum(road, 0), jnp.maximum(lane_id, 0)]
    rows = lanes.take(lane)
    end = position_at(rows, rows.length, jnp.zeros_like(rows.length), exact)
    delta = end - position
    norm = jnp.sqrt(dot2(delta[:, 0], delta[:, 1], delta[:, 0], delta[:, 1], exact))
    away = nonempty & jnp.any(delta != 0, axis=-1)
    return jnp.where(away[:, None], delta / jnp.where(away, norm, 1)[:, None], 0.0)
