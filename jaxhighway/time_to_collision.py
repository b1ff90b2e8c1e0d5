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

import jax.numpy as jnp
from jax import Array

from jaxhighway.constants import LENGTH
from jaxhighway.kinematics import heading_direction
from jaxhighway.numerics import dot2
from jaxhighway.types import Vehicles
from jaxhighway.utils import not_zero

# (offset [m], cost): the other vehicle's centre, and 5 m (half the two lengths) either side.
COLLISION_POINTS = ((0.0, 1.0), (-LENGTH, 0.5), (LENGTH, 0.5))
WINDOW = 3  # speeds and lanes kept around the observer's


def time_bins(horizon: float, policy_frequency: float) -> int:
    """T = int(horizon / (1 / policy_frequency)), highway-env's grid depth."""
    return int(horizon / (1 / policy_frequency))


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
    each prediction marks the other vehicle's own lane only. A vehicle at exactly the
    ego speed is skipped, as are predictions in the past (ttc < 0) or beyond the horizon.

    Source: highway_env/envs/common/finite_mdp.py::compute_ttc_grid,
    envs/common/observation.py::TimeToCollisionObservation.observe
    """
    v = vehicles
    f = v.speed.dtype
    n = v.speed.shape[0]
    num_speeds = target_speeds.shape[0]
    quantization = 1 / policy_frequency  # highway-env's float, divided by below
    direction = heading_direction(v.heading, exact)
    # The other vehicles' lane distance (s on the observer's lane: x, as the lanes start
    # at x = 0 along +x) and their speed projected on the observer's heading.
    distance = v.position[:, 0] - v.position[observer, 0]  # (N,)
    d_obs = direction[observer]
    projected = v.speed * dot2(direction[:, 0], direction[:, 1], d_obs[0], d_obs[1], exact)
    others = jnp.arange(n) != observer
    # The three ego speeds of the window (the speed axis clamped at both ends).
    rows = jnp.clip(v.speed_index[observer] + jnp.arange(WINDOW) - WINDOW // 2, 0, num_speeds - 1)
    ego_speed = target_speeds[rows].astype(f)  # (3,)
    valid = others[None, :] & (ego_speed[:, None] != v.speed[None, :])  # (3, N)
    closing = not_zero(ego_speed[:, None] - projected[None, :])  # (3, N)
    time = jnp.arange(bins, dtype=f)
    marks = jnp.zeros((WINDOW, n, bins), f)
    for offset, cost in COLLISION_POINTS:
        ttc = (distance[None, :] + offset) / closing  # (3, N)
        scaled = ttc / quantization
        hit = valid & (ttc >= 0)
        # int() and ceil() of the scaled ttc, compared as floats (no int overflow).
        on_bin = (jnp.floor(scaled)[..., None] == time) | (jnp.ceil(scaled)[..., None] == time)
        marks = jnp.maximum(marks, jnp.where(hit[..., None] & on_bin, cost, 0.0).astype(f))
    # The three lanes of the window; lanes off the road read 1 (certain collision).
    lanes = v.lane_index[observer] + jnp.arange(WINDOW) - WINDOW // 2  # (3,)
    same_lane = v.lane_index[None, :] == lanes[:, None]  # (lanes 3, N)
    grid = jnp.max(jnp.where(same_lane[None, :, :, None], marks[:, None], 0.0), axis=2)
    on_road = (lanes >= 0) & (lanes < lanes_count)
    grid = jnp.where(on_road[None, :, None], grid, 1.0)
    return grid.astype(jnp.float32)
