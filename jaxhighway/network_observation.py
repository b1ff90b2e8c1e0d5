"""Observations on road networks: Kinematics (highway-env's `close_objects_to` with
obstacles, intentions along the routes, ExitObservation's exit-lane x), TimeToCollision
along the observers' routes, OccupancyGrid with the on-road layer of every lane, and
LidarObservation with the obstacles. Port of highway_env/envs/common/observation.py
(highway-env 1.12.1) for `jaxhighway.network_env.NetworkEnv`; `env` is that env."""

import functools

import jax
import jax.numpy as jnp
from jax import Array

from jaxhighway.constants import LENGTH, PERCEPTION_DISTANCE
from jaxhighway.kinematics import heading_direction
from jaxhighway.lanes import LaneTable, local_angle, local_coordinates
from jaxhighway.lidar import observe_lidar
from jaxhighway.numerics import dot2
from jaxhighway.observations import kinematics_rows
from jaxhighway.occupancy_grid import (
    RELATIVE_FEATURES,
    finish,
    grid_values,
    network_road_cells,
)
from jaxhighway.routes import destination_direction
from jaxhighway.time_to_collision import connected_along_route, observe_ttc_network
from jaxhighway.types import EnvState, Vehicles


def observe(env, state: EnvState, params) -> Array:
    """The observation of every agent (or of the first controlled vehicle only,
    without an agent axis, in single-agent mode)."""
    c = env.env_config
    observers = jnp.asarray(env.controlled if env.multi_agent else env.controlled[:1])
    if c.obs_type == "TimeToCollision":

        def one(observer):
            return observe_ttc_network(
                state.vehicles, observer, int(env.controlled[0]), params.lanes,
                env.topology, connected_roads(env, state.vehicles, observer),
                params.target_speeds, c.ttc_bins, c.policy_frequency, env.bit_exact,
            )  # fmt: skip

        obs = jax.vmap(one)(observers)
    elif c.obs_type == "OccupancyGrid":
        obs = jax.vmap(functools.partial(occupancy_grid_one, env), in_axes=(None, None, 0))(
            state.vehicles, params, observers
        )
    elif c.obs_type == "LidarObservation":
        obs = jax.vmap(observe_lidar, in_axes=(None, 0, None, None, None, None, None))(
            state.vehicles, observers, c.lidar_cells, c.lidar_range, c.lidar_normalize,
            env.bit_exact, params.obstacles,
        )  # fmt: skip
    else:
        obs = jax.vmap(functools.partial(kinematics_one, env), in_axes=(None, None, 0))(
            state.vehicles, params, observers
        )
    return obs if env.multi_agent else obs[0]


def connected_roads(env, v: Vehicles, observer: Array) -> Array:
    """(D,) bool: the roads TimeToCollision searches for the observer (along its
    route where the vehicles have routes)."""
    road = env.topology.road[v.lane_index[observer]]
    layers = jnp.asarray(env.road_layers)
    if v.route is None:
        return layers[-1, road]
    return connected_along_route(
        v.route.roads[observer], v.route.head[observer], road, layers,
        jnp.asarray(env.roads_leaving_end),
    )  # fmt: skip


def vehicle_features(env, v: Vehicles, lanes: LaneTable, intentions: bool):
    """(every `Vehicle.to_dict()` feature of every vehicle, absolute, (N,) each; the
    rows of their lanes; their longitudinal coordinates on them [m]); `intentions`:
    the destination direction in cos_d, sin_d (else 0).

    Source: highway_env/vehicle/kinematics.py::Vehicle.to_dict
    """
    exact = env.bit_exact
    n, f = v.speed.shape[0], v.speed.dtype
    own = lanes.take(v.lane_index)
    s, r = local_coordinates(own, v.position, exact)
    direction = v.direction
    intention = jnp.zeros((n, 2), f)
    if intentions and v.route is not None:
        intention = destination_direction(
            v.route, env.topology.road_lanes, lanes, v.position, exact
        )
    table = {
        "presence": jnp.ones(n, f), "x": v.position[:, 0], "y": v.position[:, 1],
        "vx": v.speed * direction[:, 0], "vy": v.speed * direction[:, 1],
        "heading": v.heading, "cos_h": direction[:, 0], "sin_h": direction[:, 1],
        "cos_d": intention[:, 0], "sin_d": intention[:, 1], "long_off": s, "lat_off": r,
        "ang_off": local_angle(own, v.heading, s, exact),
    }  # fmt: skip
    return table, own, s


def occupancy_grid_one(env, v: Vehicles, params, observer: Array):
    """Source: highway_env/envs/common/observation.py::OccupancyGridObservation.observe
    (`to_dict(observer)`: intentions observed, x, y, vx, vy relative; vehicles only,
    no obstacles)."""
    grid, exact = env.env_config.occupancy_grid, env.bit_exact
    table, _, _ = vehicle_features(env, v, params.lanes, intentions=True)
    for key in RELATIVE_FEATURES:
        table[key] = table[key] - table[key][observer]
    direction = heading_direction(v.heading[observer], exact)

    def road():
        return network_road_cells(params.lanes, v.position[observer], direction, grid, exact)

    return finish(grid_values(table, v.present, direction, grid, road, exact), grid)


def kinematics_one(env, v: Vehicles, params, observer: Array) -> Array:
    """Source: highway_env/envs/common/observation.py::KinematicObservation.observe,
    road/road.py::Road.close_objects_to, vehicle/kinematics.py::Vehicle.to_dict."""
    c, exact = env.env_config, env.bit_exact
    lanes, obstacles = params.lanes, params.obstacles
    n, m = v.speed.shape[0], obstacles.position.shape[0]
    f = v.speed.dtype
    vehicle_table, own, s = vehicle_features(env, v, lanes, c.observe_intentions)
    ob_position = obstacles.position.astype(f)
    ob_heading = obstacles.heading.astype(f)
    zeros = jnp.zeros(m, f)
    # An obstacle's to_dict has no heading or lane offsets (highway-env's DataFrame
    # fills NaN there); they read 0 here (parity/DIVERGENCES.md).
    obstacle_table = {
        "presence": jnp.ones(m, f), "x": ob_position[:, 0], "y": ob_position[:, 1],
        "vx": zeros, "vy": zeros, "heading": zeros, "cos_h": jnp.cos(ob_heading),
        "sin_h": jnp.sin(ob_heading), "cos_d": zeros, "sin_d": zeros, "long_off": zeros,
        "lat_off": zeros, "ang_off": zeros,
    }  # fmt: skip
    feats = jnp.stack(
        [jnp.concatenate([vehicle_table[k], obstacle_table[k]]) for k in c.obs_features], -1
    )
    position = jnp.concatenate([v.position, ob_position])
    observer_row = None
    if c.observer_x_lane >= 0 and "x" in c.obs_features:
        # ExitObservation: the observer's x is its s on the exit lane.
        exit_lane = jax.tree.map(lambda a: a[c.observer_x_lane], lanes)
        exit_s, _ = local_coordinates(exit_lane, v.position[observer], exact)
        observer_row = feats[observer].at[c.obs_features.index("x")].set(exit_s)
    lane = jax.tree.map(lambda a: a[observer], own)
    s_all, _ = local_coordinates(lane, position, exact)
    lane_distance = s_all - s[observer]
    delta = position - v.position[observer]
    dist = jnp.sqrt(dot2(delta[:, 0], delta[:, 1], delta[:, 0], delta[:, 1], exact))
    ahead = lane_distance > -2 * LENGTH
    is_vehicle = jnp.arange(n + m) < n
    close = (dist < PERCEPTION_DISTANCE) & (jnp.arange(n + m) != observer)
    vehicle_close = close & (ahead | c.see_behind)
    obstacle_close = close & ahead & c.include_obstacles
    close = jnp.where(is_vehicle, vehicle_close, obstacle_close)
    if v.present is not None:
        close = close & jnp.concatenate([v.present, jnp.ones(m, bool)])
    return kinematics_rows(feats, observer, close, jnp.abs(lane_distance), c, observer_row)
