"""What each vehicle of a road network sees in a frame, dense path: every object's
coordinates on every lane, and each vehicle's front and rear objects on a lane. Port of
highway_env/road/road.py::Road.neighbour_vehicles and vehicle/objects.py::lane_distance_to
(highway-env 1.12.1).

Objects are indexed 0 .. N - 1 for the vehicles (in `road.vehicles` order) and N .. N + M - 1
for the static obstacles (`road.objects`), -1 for none. Every distance is highway-env's
`lane_distance_to`: longitudinal coordinates on the *ego's current lane*, so it is computed
per pair (`Geometry.lane_distance`), not from x.
"""

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax import Array

from jaxhighway.lanes import LaneTable, closest_lane_from, on_every_lane, on_lane
from jaxhighway.road_following import RoadTopology
from jaxhighway.types import Vehicles
from jaxhighway.utils import not_zero


@struct.dataclass
class Obstacles:
    """Static obstacles (highway-env's `Obstacle` in `road.objects`), 2 x 2 m, speed 0.

    Attributes:
        position: (num_obstacles, 2) [m].
        heading: (num_obstacles,) [rad].
    """

    position: Array
    heading: Array

    @staticmethod
    def none(dtype) -> "Obstacles":
        """A road without obstacles."""
        return Obstacles(position=jnp.zeros((0, 2), dtype), heading=jnp.zeros(0, dtype))


@struct.dataclass
class Geometry:
    """Per-frame quantities of every object, shared by the decisions.

    Attributes:
        position: (O, 2) [m] vehicles then obstacles.
        speed: (O,) [m/s] (0 for obstacles).
        velocity, direction: (O, 2).
        lane_s, lane_r: (L, O) [m] local coordinates of every object on every lane.
        seen_s, seen: (L, O) [m] and bool: each object's coordinate as lane l's
            neighbour search sees it (on the first of its search lanes it is on, plus
            that lane's offset) and whether some search lane has it.
        lane_distance: (N, O) [m], s of object j minus s of vehicle i, both on vehicle
            i's current lane (`lane_distance_to`); (O, O) where the road has linear
            traffic and obstacles, the obstacles' rows on their own lanes (a linear
            decider predicts an obstacle behind it too).
        speed_ratio: (N,) max(v, 0) / |not_zero(target speed clipped to the lane's
            speed limit)|, the IDM free-road ratio.
    """

    position: Array
    speed: Array
    velocity: Array
    direction: Array
    lane_s: Array
    lane_r: Array
    seen_s: Array
    seen: Array
    lane_distance: Array
    speed_ratio: Array


def geometry(
    v: Vehicles,
    obstacles: Obstacles,
    lanes: LaneTable,
    topo: RoadTopology,
    direction: Array,
    exact: bool,
    coordinates: tuple[Array, Array] | None = None,
) -> Geometry:
    """`Geometry` of the current state; `direction`: (N, 2) (cos, sin) of the headings;
    `coordinates`: every object's `on_every_lane` (s, r), (O, L) each, where the caller
    has them (the frame loop carries the vehicles' from their lane update).

    Every object's local coordinates on every lane are computed once (L x O), and each
    query below gathers rows of them: cheaper than coordinates per (query, object).
    """
    n = v.speed.shape[0]
    m = obstacles.position.shape[0]
    f = v.speed.dtype
    obstacle_direction = jnp.stack([jnp.cos(obstacles.heading), jnp.sin(obstacles.heading)], -1)
    position = jnp.concatenate([v.position, obstacles.position.astype(f)])
    if coordinates is None:
        coordinates = on_every_lane(lanes, position, exact)  # (O, L)
    s, r = coordinates[0].T, coordinates[1].T  # (L, O)
    rows = jax.tree.map(lambda a: a[:, None] if a.ndim == 1 else a[:, None, :], lanes)
    on = on_lane(rows, s, r, margin=1.0)
    if v.present is not None:  # absent vehicles are on no lane: no one's neighbour
        on = on & jnp.concatenate([v.present, jnp.ones(m, bool)])[None, :]
    search = np.asarray(topo.search_lanes)
    if search.shape[1] == 1:  # the lane itself only
        seen_s, seen = s, on
    else:
        valid = search >= 0
        lanes_c = np.maximum(search, 0)
        s_c = s[lanes_c] + topo.search_offsets[..., None]  # (L, S, O)
        on_c = on[lanes_c] & valid[..., None]
        first = jnp.argmax(on_c, axis=1)
        seen = jnp.any(on_c, axis=1)
        seen_s = jnp.take_along_axis(s_c, first[:, None, :], axis=1)[:, 0]
    lane_of = v.lane_index
    if v.behavior is not None and m:  # RoadObject.__init__'s lane, fixed for an obstacle
        obstacle_heading = obstacles.heading.astype(f)
        obstacle_lane = closest_lane_from(lanes, coordinates[0][n:], coordinates[1][n:],
                                          obstacle_heading, exact)  # fmt: skip
        lane_of = jnp.concatenate([lane_of, obstacle_lane])
    own_s = s[lane_of]  # (N, O), or (O, O)
    s_self = jnp.diagonal(own_s[:, : own_s.shape[0]])
    limit = lanes.speed_limit[v.lane_index]
    target = jnp.clip(v.target_speed, 0, limit)
    return Geometry(
        position=position,
        speed=jnp.concatenate([v.speed, jnp.zeros(m, f)]),
        velocity=jnp.concatenate([v.speed[:, None] * direction, jnp.zeros((m, 2), f)]),
        direction=jnp.concatenate([direction, obstacle_direction.astype(f)]),
        lane_s=s,
        lane_r=r,
        seen_s=seen_s,
        seen=seen,
        lane_distance=own_s - s_self[:, None],
        speed_ratio=jnp.maximum(v.speed, 0) / jnp.abs(not_zero(target)),
    )


def neighbours(g: Geometry, query: Array) -> tuple[Array, Array]:
    """Front and rear object of every vehicle i on lane `query[..., i]`.

    Objects on the lane (1 m lateral margin, with its longitudinal range), or on the
    first matching connected segment with its offset; the front is the smallest s >= s_i
    (the last object on ties), the rear the largest s < s_i (the first on ties).

    Args:
        g: the frame's geometry.
        query: (..., N) int lane ids (valid).

    Returns:
        (front, rear): (..., N) int32 object ids, -1 where there is none.

    Source: highway_env/road/road.py::Road.neighbour_vehicles
    """
    n = query.shape[-1]
    num_objects = g.position.shape[0]
    s_obj, matched = g.seen_s[query], g.seen[query]  # (..., N, O)
    s_self = jnp.diagonal(g.lane_s[query][..., :n], axis1=-2, axis2=-1)  # on the main lane
    slots = jnp.arange(n)
    others = jnp.arange(num_objects)[None, :] != slots[:, None]
    candidate = matched & others
    ahead = candidate & (s_self[..., None] <= s_obj)
    behind = candidate & (s_obj < s_self[..., None])
    # highway-env's loop over the objects, unrolled (few objects; XLA:CPU's reductions
    # over such a short minor axis are much slower than these elementwise updates).
    shape = s_self.shape
    s_front = jnp.full(shape, jnp.inf, s_obj.dtype)
    s_rear = jnp.full(shape, -jnp.inf, s_obj.dtype)
    front = jnp.full(shape, -1, jnp.int32)
    rear = jnp.full(shape, -1, jnp.int32)
    for j in range(num_objects):
        s_j = s_obj[..., j]
        to_front = ahead[..., j] & (s_j <= s_front)
        to_rear = behind[..., j] & (s_j > s_rear)
        s_front, front = jnp.where(to_front, s_j, s_front), jnp.where(to_front, j, front)
        s_rear, rear = jnp.where(to_rear, s_j, s_rear), jnp.where(to_rear, j, rear)
    return front.astype(jnp.int32), rear.astype(jnp.int32)
