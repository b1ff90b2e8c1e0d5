"""OccupancyGrid observation, on the straight highway and on road networks. Port of
highway_env/envs/common/observation.py::OccupancyGridObservation (highway-env 1.12.1),
with its on-road layer `fill_road_layer_by_lanes`.

The grid has one layer per feature and (nx, ny) cells of `grid_step` metres covering
`grid_size` around the observer: axis 1 is x (the observer's forward axis with
`align_to_vehicle_axes`), axis 2 is y. A vehicle-feature layer holds, in the cell of each
vehicle's relative position, that vehicle's feature (relative x, y, vx, vy; the others
absolute; normalised by `features_range`); where several vehicles share a cell the
earliest in `road.vehicles` order wins (highway-env writes them in reverse order), so
the first controlled vehicle wins its own cell. The `on_road` layer is 1 in the cells of
lane-centre waypoints sampled every min(grid_step) m within 100 m (along the lane) of
the observer, on every lane of the road. Empty cells are NaN until the output: 0 in
float32, and 0 in an `as_image` uint8 grid, where a feature of value 0 reads 127.

Every step rounds as highway-env's NumPy code: the divisions are IEEE ones
(`utils.divide`), the waypoints are `np.arange`'s, and with `exact` the rotation rounds
as NumPy's 2 x 2 matmul (`numerics.matvec2`).
"""

from collections.abc import Callable

import jax
import jax.numpy as jnp
from jax import Array

from jaxhighway.constants import LANE_LENGTH, LANE_WIDTH
from jaxhighway.kinematics import heading_direction
from jaxhighway.lanes import LaneTable, on_every_lane, position_at
from jaxhighway.numerics import matvec2
from jaxhighway.observations import feature_table
from jaxhighway.params import OccupancyGridConfig
from jaxhighway.types import Vehicles
from jaxhighway.utils import divide, lmap, wrap_to_pi

LANE_PERCEPTION_DISTANCE = 100.0  # [m] fill_road_layer_by_lanes' default
RELATIVE_FEATURES = ("x", "y", "vx", "vy")  # Vehicle.to_dict(origin_vehicle) subtracts these


def max_waypoints(grid: OccupancyGridConfig) -> int:
    """Static bound on the waypoints per lane: np.arange's ceil(200 / step) may read one
    more than 200 / step when s0 + 100 and s0 - 100 round apart by more than 200."""
    return int(2 * LANE_PERCEPTION_DISTANCE // min(grid.grid_step)) + 2


def vehicle_features(vehicles: Vehicles, observer: Array, exact: bool) -> dict[str, Array]:
    """Every `Vehicle.to_dict(observer)` feature of every vehicle, (num_vehicles,) each:
    x, y, vx, vy relative to the observer in world axes, the others absolute.

    Source: highway_env/vehicle/kinematics.py::Vehicle.to_dict
    """
    v = vehicles
    table = feature_table(v, observe_intentions=True)
    direction = heading_direction(v.heading, exact)  # Vehicle.direction, as NumPy with exact
    velocity = v.speed[:, None] * direction
    table.update(
        vx=velocity[:, 0],
        vy=velocity[:, 1],
        cos_h=direction[:, 0],
        sin_h=direction[:, 1],
        ang_off=wrap_to_pi(v.heading, exact),  # lane heading 0: local_angle = wrap(heading)
    )
    for key in RELATIVE_FEATURES:
        table[key] = table[key] - table[key][observer]
    return table


def cell_index(px: Array, py: Array, direction: Array, grid: OccupancyGridConfig,
               exact: bool) -> Array:  # fmt: skip
    """Flat cell index i * ny + j of positions relative to the observer, -1 outside.

    Args:
        px, py: (...,) [m] positions relative to the observer, world axes.
        direction: (2,) the observer's (cos, sin) heading, used with
            `align_to_vehicle_axes` (the rotation [[c, s], [-s, c]] @ p).
        grid: the options; exact: NumPy's matmul rounding.

    Source: highway_env/envs/common/observation.py::OccupancyGridObservation.pos_to_index
    """
    if grid.align_to_vehicle_axes:
        c, s = direction[0], direction[1]
        px, py = matvec2(c, s, px, py, exact), matvec2(-s, c, px, py, exact)
    (x_min, _), (y_min, _) = grid.grid_size
    # floor as floats: a far vehicle's index may not fit an int.
    i = jnp.floor(divide(px - x_min, grid.grid_step[0]))
    j = jnp.floor(divide(py - y_min, grid.grid_step[1]))
    nx, ny = grid.cells
    inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
    flat = jnp.where(inside, i, 0).astype(jnp.int32) * ny + jnp.where(inside, j, 0).astype(
        jnp.int32
    )
    return jnp.where(inside, flat, -1)


def waypoints(origin: Array, length: Array, grid: OccupancyGridConfig) -> tuple[Array, Array]:
    """The on_road layer's waypoints on one lane: np.arange(origin - 100, origin + 100,
    min(grid_step)) clipped to [0, length], as NumPy computes its elements (start,
    start + step, then start + i * delta with delta = (start + step) - start).

    Args:
        origin: () [m] the observer's longitudinal coordinate on the lane.
        length: () [m] the lane's length.

    Returns:
        (s, valid): (max_waypoints,) [m] and bool (False beyond np.arange's length).
    """
    step = min(grid.grid_step)
    barrier = jax.lax.optimization_barrier
    # The barriers keep XLA from folding (s0 + 100) - (s0 - 100) into 200, (start + step)
    # - start into step, and from fusing i * delta into the add (NumPy rounds twice).
    start, stop = barrier((origin - LANE_PERCEPTION_DISTANCE, origin + LANE_PERCEPTION_DISTANCE))
    count = jnp.ceil(divide(stop - start, step))
    second = barrier(start + step)
    delta = second - start
    i = jnp.arange(max_waypoints(grid))
    later = start + barrier(i.astype(start.dtype) * delta)
    s = jnp.where(i == 0, start, jnp.where(i == 1, second, later))
    return jnp.clip(s, 0.0, length), i < count


def road_cells(observer_position: Array, direction: Array, lanes_count: int,
               grid: OccupancyGridConfig, exact: bool) -> Array:  # fmt: skip
    """(lanes_count * max_waypoints,) flat cells of the on_road layer's waypoints on the
    straight highway, -1 for none (outside the grid, or beyond np.arange's length).

    Every lane starts at x = 0 along +x, so the observer's s on each is its x, and the
    centre-line points are (s, 4 k).

    Source: highway_env/envs/common/observation.py::OccupancyGridObservation.
    fill_road_layer_by_lanes, highway_env/road/lane.py::StraightLane.position
    """
    ox, oy = observer_position[0], observer_position[1]
    s, valid = waypoints(ox, jnp.asarray(LANE_LENGTH, ox.dtype), grid)
    lane_y = LANE_WIDTH * jnp.arange(lanes_count, dtype=s.dtype)
    px = jnp.broadcast_to(s[None, :] - ox, (lanes_count, s.shape[0]))
    py = jnp.broadcast_to(lane_y[:, None] - oy, px.shape)
    cells = cell_index(px, py, direction, grid, exact)
    return jnp.where(valid[None, :], cells, -1).reshape(-1)


def network_road_cells(lanes: LaneTable, observer_position: Array, direction: Array,
                       grid: OccupancyGridConfig, exact: bool) -> Array:  # fmt: skip
    """(L * max_waypoints,) flat cells of the on_road layer's waypoints on every lane of a
    road network (straight, sine and circular), -1 for none.

    Source: highway_env/envs/common/observation.py::OccupancyGridObservation.
    fill_road_layer_by_lanes, highway_env/road/lane.py::*Lane.position
    """
    origin, _ = on_every_lane(lanes, observer_position, exact)  # (L,)
    s, valid = jax.vmap(waypoints, in_axes=(0, 0, None))(origin, lanes.length, grid)
    rows = jax.tree.map(lambda a: a[:, None] if a.ndim == 1 else a[:, None, :], lanes)
    points = position_at(rows, s, jnp.zeros_like(s), exact)  # (L, W, 2)
    px = points[..., 0] - observer_position[0]
    py = points[..., 1] - observer_position[1]
    cells = cell_index(px, py, direction, grid, exact)
    return jnp.where(valid, cells, -1).reshape(-1)


def occupancy_grid_values(vehicles: Vehicles, observer: Array, grid: OccupancyGridConfig,
                          lanes_count: int, exact: bool = False) -> Array:  # fmt: skip
    """highway-env's grid on the straight highway before its clip and cast
    (`OccupancyGridObservation.grid` after `observe()`): (num_features, nx, ny) in the
    simulator's float dtype, NaN in the cells no vehicle (or waypoint) fills.

    Args:
        vehicles: the state (lanes along +x from x = 0, lane k at y = 4k).
        observer: () int slot of the observing vehicle.
        grid: the options; lanes_count: lanes of the road.
        exact: NumPy's rounding of cos, sin and the rotation (`jaxhighway.numerics`).

    Source: highway_env/envs/common/observation.py::OccupancyGridObservation.observe
    """
    v = vehicles
    direction = heading_direction(v.heading[observer], exact)
    return grid_values(
        vehicle_features(v, observer, exact), v.present, direction, grid,
        lambda: road_cells(v.position[observer], direction, lanes_count, grid, exact), exact,
    )  # fmt: skip


def grid_values(
    table: dict[str, Array], present: Array | None, direction: Array,
    grid: OccupancyGridConfig, road: Callable[[], Array], exact: bool,
) -> Array:  # fmt: skip
    """The raw grid (as `occupancy_grid_values`) of any road.

    Args:
        table: every `Vehicle.to_dict(observer)` feature of every vehicle, (N,) each
            (x, y, vx, vy relative to the observer).
        present: (N,) bool, or None (every slot holds a vehicle).
        direction: (2,) the observer's (cos, sin) heading.
        grid: the options.
        road: () -> the on_road layer's flat cells (-1 for none), called if it is a feature.
        exact: NumPy's rounding of the rotation.
    """
    n = table["x"].shape[0]
    nx, ny = grid.cells
    num_cells = nx * ny
    ranges = grid.ranges
    normalised = {k: lmap(x, ranges[k], (-1, 1)) if k in ranges else x for k, x in table.items()}
    # The cell of each vehicle, from its normalised x, y mapped back (highway-env's round
    # trip, which can round a position across a cell boundary).
    px, py = (lmap(normalised[k], (-1, 1), ranges[k]) if k in ranges else table[k]
              for k in ("x", "y"))  # fmt: skip
    cells = cell_index(px, py, direction, grid, exact)
    if present is not None:
        cells = jnp.where(present, cells, -1)
    # The earliest vehicle of each cell (highway-env writes in reverse order: the last
    # write, the earliest vehicle, stays); out-of-grid vehicles go to a spare cell.
    owner = jnp.full(num_cells + 1, n, jnp.int32)
    owner = owner.at[jnp.where(cells >= 0, cells, num_cells)].min(jnp.arange(n, dtype=jnp.int32))
    owner = owner[:num_cells]
    occupied = owner < n
    owner = jnp.minimum(owner, n - 1)
    nan = jnp.full(num_cells, jnp.nan, table["x"].dtype)
    layers = []
    road_layer = None
    for feature in grid.features:
        if feature == "on_road":
            if road_layer is None:
                marked = road()
                hit = (
                    jnp.zeros(num_cells + 1, bool)
                    .at[jnp.where(marked >= 0, marked, num_cells)]
                    .set(True)
                )
                road_layer = jnp.where(hit[:num_cells], jnp.ones_like(nan), nan)
            layers.append(road_layer)
        else:
            layers.append(jnp.where(occupied, normalised[feature][owner], nan))
    return jnp.stack(layers).reshape(len(grid.features), nx, ny)


def finish(values: Array, grid: OccupancyGridConfig) -> Array:
    """highway-env's output from the raw grid: clipped to [-1, 1] with `clip`; then
    float32 with NaN -> 0, or with `as_image` uint8 (clip(v) + 1) / 2 * 255 truncated,
    NaN -> 0 (NumPy's cast of NaN to uint8 on x86)."""
    g = jnp.clip(values, -1, 1) if grid.clip else values
    empty = jnp.isnan(g)
    if grid.as_image:
        # Barriers: XLA would fold (x / 2) * 255 into x * 127.5, which rounds differently.
        half = jax.lax.optimization_barrier((jnp.clip(g, -1, 1) + 1) / 2)
        pixels = jnp.where(empty, 0.0, half * 255)
        return pixels.astype(jnp.uint8)
    return jnp.where(empty, 0.0, g).astype(jnp.float32)


@jax.named_scope("occupancy_grid.observe_occupancy_grid")
def observe_occupancy_grid(vehicles: Vehicles, observer: Array, grid: OccupancyGridConfig,
                           lanes_count: int, exact: bool = False) -> Array:  # fmt: skip
    """OccupancyGrid observation of one observer: (num_features, nx, ny) float32, or
    uint8 with `as_image`. Arguments as `occupancy_grid_values`."""
    return finish(occupancy_grid_values(vehicles, observer, grid, lanes_count, exact), grid)
