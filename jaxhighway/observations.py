"""Kinematics observation. Port of highway_env/envs/common/observation.py::
KinematicObservation and highway_env/road/road.py::Road.close_objects_to (highway-env 1.12.1)."""

import jax
import jax.numpy as jnp
from jax import Array

from jaxhighway.constants import LANE_WIDTH, LENGTH, MAX_SPEED, PERCEPTION_DISTANCE
from jaxhighway.numerics import dot2
from jaxhighway.params import EnvConfig
from jaxhighway.road import local_coordinates
from jaxhighway.types import Vehicles
from jaxhighway.utils import lmap, wrap_to_pi

RELATIVE_FEATURES = ("x", "y", "vx", "vy")


def feature_table(vehicles: Vehicles, observe_intentions: bool) -> dict[str, Array]:
    """Every Kinematics feature of every vehicle, absolute, (num_vehicles,) each.

    Source: highway_env/vehicle/kinematics.py::Vehicle.to_dict
    """
    v = vehicles
    direction = v.direction
    velocity = v.speed[:, None] * direction
    s, r = local_coordinates(v.position, v.lane_index)
    zeros = jnp.zeros_like(v.speed)
    # No route on the highway: the destination is the vehicle's own position, so the
    # destination direction is 0 whether or not intentions are observed.
    del observe_intentions
    return {
        "presence": jnp.ones_like(v.speed),
        "x": v.position[:, 0],
        "y": v.position[:, 1],
        "vx": velocity[:, 0],
        "vy": velocity[:, 1],
        "heading": v.heading,
        "cos_h": direction[:, 0],
        "sin_h": direction[:, 1],
        "cos_d": zeros,
        "sin_d": zeros,
        "long_off": s,
        "lat_off": r,
        "ang_off": wrap_to_pi(v.heading),
    }


def features_range(config: EnvConfig) -> dict[str, tuple[float, float]]:
    """Normalisation ranges: the configured ones, or highway-env's lazy defaults.

    Source: highway_env/envs/common/observation.py::KinematicObservation.normalize_obs
    """
    if config.features_range is not None:
        return {name: (lo, hi) for name, lo, hi in config.features_range}
    y = LANE_WIDTH * config.lanes_count
    return {
        "x": (-5.0 * MAX_SPEED, 5.0 * MAX_SPEED),
        "y": (-y, y),
        "vx": (-2 * MAX_SPEED, 2 * MAX_SPEED),
        "vy": (-2 * MAX_SPEED, 2 * MAX_SPEED),
    }


@jax.named_scope("observations.observe_kinematics")
def observe_kinematics(
    vehicles: Vehicles, observer: Array, config: EnvConfig, exact: bool = False
) -> Array:
    """Kinematics observation of one observer, (obs_vehicles, num_features) float32.

    Row 0 is the observer in absolute coordinates; then up to obs_vehicles - 1 vehicles
    within 200 m (and, unless see_behind, less than 10 m behind), sorted by |dx| with a
    stable sort, relative to the observer unless `absolute`; normalised, clipped, and
    zero-padded.

    Args:
        vehicles: the state.
        observer: () int slot of the observing vehicle.
        config: static config.
        exact: NumPy's rounding of the distance (see `jaxhighway.numerics`).

    Source: highway_env/envs/common/observation.py::KinematicObservation.observe
    """
    n = vehicles.speed.shape[0]
    table = feature_table(vehicles, config.observe_intentions)
    feats = jnp.stack([table[f] for f in config.obs_features], axis=-1)  # (N, F)
    # 1. Close vehicles in highway-env's order.
    delta = vehicles.position - vehicles.position[observer]
    dist = jnp.sqrt(dot2(delta[:, 0], delta[:, 1], delta[:, 0], delta[:, 1], exact))
    dx = delta[:, 0]
    close = (dist < PERCEPTION_DISTANCE) & (jnp.arange(n) != observer)
    if not config.see_behind:
        close = close & (dx > -2 * LENGTH)
    return kinematics_rows(feats, observer, close, jnp.abs(dx), config)


def kinematics_rows(
    feats: Array, observer: Array, close: Array, sort_key: Array, config: EnvConfig,
    observer_row: Array | None = None,
) -> Array:  # fmt: skip
    """The Kinematics observation from every object's features.

    Args:
        feats: (num_objects, num_features) absolute features, in `config.obs_features`
            order (vehicles, then obstacles).
        observer: () int row of the observer.
        close: (num_objects,) bool, objects highway-env's `close_objects_to` keeps.
        sort_key: (num_objects,) |lane distance| to the observer, sorted stably.
        config: static config.
        observer_row: (num_features,) the observer's own row where it differs from its
            features (ExitObservation's x); the others stay relative to its features.

    Returns:
        (obs_vehicles, num_features) float32.

    Source: highway_env/envs/common/observation.py::KinematicObservation.observe
    """
    n = feats.shape[0]
    count = config.obs_vehicles_count - 1
    me = feats[observer]
    key = jnp.where(close, sort_key, jnp.inf)
    kept = min(count, n)
    order = jnp.argsort(key, stable=True)[:kept]
    present = close[order]
    others = feats[order]
    if not config.absolute:
        offset = jnp.stack(
            [me[i] if f in RELATIVE_FEATURES else jnp.zeros_like(me[i])
             for i, f in enumerate(config.obs_features)]
        )  # fmt: skip
        others = others - offset
    first = me if observer_row is None else observer_row
    obs = jnp.concatenate([first[None], others], axis=0)
    # 2. Normalise and clip the ranged features; padded rows stay exactly zero.
    if config.normalize:
        ranges = features_range(config)
        cols = []
        for i, f in enumerate(config.obs_features):
            col = obs[:, i]
            if f in ranges:
                col = lmap(col, ranges[f], (-1, 1))
                if config.clip:
                    col = jnp.clip(col, -1, 1)
            cols.append(col)
        obs = jnp.stack(cols, axis=-1)
    row_present = jnp.concatenate([jnp.ones((1,), bool), present])
    obs = jnp.where(row_present[:, None], obs, 0.0)
    if kept < count:
        pad = jnp.zeros((count - kept, obs.shape[1]), obs.dtype)
        obs = jnp.concatenate([obs, pad], axis=0)
    return obs.astype(jnp.float32)
