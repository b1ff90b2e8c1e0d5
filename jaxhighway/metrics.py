"""Driving metrics of controlled vehicles: pure functions over a rollout, jit- and vmap-able.

A rollout is a `DrivingRecord` with a leading time axis (T, ..., num_agents), one row
per env step, built by `record_step` from the vehicles before and after the step (or by
`rollout`). Each metric reduces over time and every other axis, and is named after what
it measures:

- `collision_rate`, `off_road_rate`, `completion_rate`: fractions of agent-episodes;
- `collision_types`: the first crash's type (front, rear, side) from the bearing of the
  vehicle it hit, in the ego's frame;
- `speed_histogram`, `acceleration_histogram` (the social-agents study's bins at 0.28,
  1.23 and 2.12 m/s2 by default), `jerk_histogram`: fractions of valid steps;
- `time_headway`, `time_to_collision`: distributions over the steps with a vehicle ahead
  on the ego's lane;
- `neighbour_distance`, `density`: the nearest vehicle and the vehicles around.

`summarize` gathers them into one dict. Record a highway-env rollout the same way from
`parity.from_highway_env` states and the metrics compare one for one.
"""

import functools

import jax
import jax.numpy as jnp
from flax import struct
from jax import Array

from jaxhighway.constants import LENGTH
from jaxhighway.types import Vehicles

ACCELERATION_BINS = (0.28, 1.23, 2.12)  # [m/s2] the social-agents study's |a| bins
SPEED_BINS = (10.0, 15.0, 20.0, 25.0, 30.0)  # [m/s]
JERK_BINS = (1.0, 3.0, 10.0)  # [m/s3]
HEADWAY_BINS = (0.5, 1.0, 1.5, 2.0, 3.0)  # [s]
TTC_BINS = (1.0, 2.0, 4.0, 8.0)  # [s]
DENSITY_RADIUS = 100.0  # [m] vehicles counted within this distance of the ego
# Bearing of the vehicle hit, in the ego's frame [rad]: within +-pi/4 of the heading it
# was ahead (a front collision), within pi/4 of the back behind (rear), else side.
FRONT_CONE = jnp.pi / 4
COLLISION_TYPES = ("front", "rear", "side")


@struct.dataclass
class DrivingRecord:
    """One env step of each controlled vehicle; every field (..., num_agents).

    Attributes:
        valid: the agent was alive (not yet terminated) in a running episode.
        speed: [m/s] after the step.
        acceleration: [m/s2] speed change over the step / step period.
        crashed: crashed (sticky) after the step.
        on_road: on a lane after the step.
        ended: the episode ended at this step (terminated or time limit / goal).
        front_gap: [m] bumper-to-bumper distance to the vehicle ahead on the ego's lane
            (inf without one).
        closing_speed: [m/s] ego speed - speed of that vehicle (0 without one).
        nearest_distance: [m] centre distance to the nearest other vehicle.
        neighbours: vehicles within `DENSITY_RADIUS` of the ego.
        impact_bearing: [rad] bearing in the ego's frame of the nearest crashed vehicle
            (the one a crash involves; the nearest vehicle if none is crashed).
    """

    valid: Array
    speed: Array
    acceleration: Array
    crashed: Array
    on_road: Array
    ended: Array
    front_gap: Array
    closing_speed: Array
    nearest_distance: Array
    neighbours: Array
    impact_bearing: Array


def record_step(
    before: Vehicles,
    after: Vehicles,
    controlled: Array,
    info: dict,
    valid: Array,
    period: float,
) -> DrivingRecord:
    """The `DrivingRecord` row of one env step.

    Args:
        before, after: the vehicles before and after the step (one env, no batch axis).
        controlled: (num_agents,) int slots of the controlled vehicles.
        info: the step's info (`on_road` (num_agents,), `done` ()).
        valid: (num_agents,) bool, which agents count at this step.
        period: env step period 1 / policy_frequency [s].
    """
    controlled = jnp.asarray(controlled)
    n = after.speed.shape[0]
    ego_pos = after.position[controlled]
    rel = after.position[None, :, :] - ego_pos[:, None, :]  # (A, N, 2)
    h = after.heading[controlled]
    c, s = jnp.cos(h)[:, None], jnp.sin(h)[:, None]
    lon = rel[..., 0] * c + rel[..., 1] * s
    lat = -rel[..., 0] * s + rel[..., 1] * c
    dist = jnp.hypot(rel[..., 0], rel[..., 1])
    other = jnp.arange(n)[None, :] != controlled[:, None]
    if after.present is not None:
        other = other & after.present[None, :]
    same_lane = after.lane_index[None, :] == after.lane_index[controlled][:, None]
    ahead = other & same_lane & (lon > 0)
    lon_ahead = jnp.where(ahead, lon, jnp.inf)
    front = jnp.argmin(lon_ahead, axis=1)
    has_front = jnp.any(ahead, axis=1)
    gap = jnp.maximum(jnp.min(lon_ahead, axis=1) - LENGTH, 0.0)
    ego_speed = after.speed[controlled]
    closing = jnp.where(has_front, ego_speed - after.speed[front], 0.0)
    other_dist = jnp.where(other, dist, jnp.inf)
    crashed_other = other & after.crashed[None, :]
    partner = jnp.where(
        jnp.any(crashed_other, axis=1),
        jnp.argmin(jnp.where(crashed_other, dist, jnp.inf), axis=1),
        jnp.argmin(other_dist, axis=1),
    )
    rows = jnp.arange(controlled.shape[0])
    bearing = jnp.arctan2(lat[rows, partner], lon[rows, partner])
    return DrivingRecord(
        valid=valid,
        speed=ego_speed,
        acceleration=(ego_speed - before.speed[controlled]) / period,
        crashed=after.crashed[controlled],
        on_road=jnp.broadcast_to(info["on_road"], valid.shape),
        ended=jnp.broadcast_to(info["done"], valid.shape),
        front_gap=jnp.where(has_front, gap, jnp.inf),
        closing_speed=closing,
        nearest_distance=jnp.min(other_dist, axis=1),
        neighbours=jnp.sum(other & (dist < DENSITY_RADIUS), axis=1),
        impact_bearing=bearing,
    )


def rollout(env, params, policy, key: Array, num_episodes: int, num_steps: int | None = None):
    """Run `num_episodes` episodes without auto-reset and record them.

    Args:
        env, params: from `jaxhighway.make`.
        policy: `policy(key, obs) -> action` for one env (vmapped here).
        key: PRNG key (episode i resets from split(key_reset, num_episodes)[i]).
        num_episodes: parallel episodes.
        num_steps: env steps (static), default `env.episode_step_bound(params)` (give it
            where `params` are traced); an agent counts until it terminates, an episode
            until it ends.

    Returns:
        (DrivingRecord (num_steps, num_episodes, num_agents), per-agent returns
        (num_episodes, num_agents)).
    """
    num_steps = env.episode_step_bound(params) if num_steps is None else num_steps
    controlled = jnp.asarray(env.controlled)
    period = 1 / env.env_config.policy_frequency
    num_agents = controlled.shape[0]
    key_reset, key_act = jax.random.split(key)
    obs, state = jax.vmap(env.reset_env, in_axes=(0, None))(
        jax.random.split(key_reset, num_episodes), params
    )

    def one_step(obs, state, alive, running, key):
        action = policy(key, obs)
        obs, after, reward, terminated, _, info = env.step_env(key, state, action, params)
        valid = alive & running
        reward = jnp.broadcast_to(reward, (num_agents,))
        terminated = jnp.broadcast_to(terminated, (num_agents,))
        row = record_step(state.vehicles, after.vehicles, controlled, info, valid, period)
        return obs, after, alive & ~terminated, running & ~info["done"], reward * valid, row

    def scan_step(carry, key):
        obs, state, alive, running, ret = carry
        keys = jax.random.split(key, num_episodes)
        obs, state, alive, running, reward, row = jax.vmap(one_step)(
            obs, state, alive, running, keys
        )
        return (obs, state, alive, running, ret + reward), row

    alive = jnp.ones((num_episodes, num_agents), bool)
    running = jnp.ones((num_episodes,), bool)
    ret = jnp.zeros((num_episodes, num_agents), jnp.float32)
    carry, record = jax.lax.scan(
        scan_step, (obs, state, alive, running, ret), jax.random.split(key_act, num_steps)
    )
    return record, carry[-1]


# ---------------------------------------------------------------- per agent-episode
def _episode_any(record: DrivingRecord, field: Array) -> Array:
    """(..., num_agents) whether `field` held at some valid step."""
    return jnp.any(field & record.valid, axis=0)


def collision_rate(record: DrivingRecord) -> Array:
    """Fraction of agent-episodes with a crash."""
    return jnp.mean(_episode_any(record, record.crashed))


def off_road_rate(record: DrivingRecord) -> Array:
    """Fraction of agent-episodes that left the road at some step."""
    return jnp.mean(_episode_any(record, ~record.on_road))


def completion_rate(record: DrivingRecord) -> Array:
    """Fraction of agent-episodes that reached the episode's end (time limit or goal)
    without a crash and without leaving the road."""
    ended = jnp.any(record.ended & record.valid, axis=0)
    failed = _episode_any(record, record.crashed | ~record.on_road)
    return jnp.mean(ended & ~failed)


def collision_types(record: DrivingRecord) -> Array:
    """(3,) fractions of the first crashes that were front, rear and side collisions
    (from `impact_bearing` at the first crashed step; zeros without crashes)."""
    crash_now = record.crashed & record.valid
    first = jnp.argmax(crash_now, axis=0)
    crashed = jnp.any(crash_now, axis=0)
    bearing = jnp.take_along_axis(record.impact_bearing, first[None], axis=0)[0]
    angle = jnp.abs(bearing)
    kind = jnp.where(angle <= FRONT_CONE, 0, jnp.where(angle >= jnp.pi - FRONT_CONE, 1, 2))
    counts = jnp.stack([jnp.sum(crashed & (kind == k)) for k in range(3)])
    return counts / jnp.maximum(jnp.sum(crashed), 1)


# ---------------------------------------------------------------- per step
def histogram(values: Array, mask: Array, bins: tuple[float, ...]) -> Array:
    """(len(bins) + 1,) fractions of the masked `values` in (-inf, b0), [b0, b1), ...,
    [b_last, inf); zeros where nothing is masked in."""
    index = jnp.searchsorted(jnp.asarray(bins, values.dtype), values, side="right")
    counts = jnp.stack([jnp.sum(mask & (index == k)) for k in range(len(bins) + 1)])
    return counts / jnp.maximum(jnp.sum(mask), 1)


def _masked_mean(values: Array, mask: Array) -> Array:
    return jnp.sum(jnp.where(mask, values, 0.0)) / jnp.maximum(jnp.sum(mask), 1)


def speed_histogram(record: DrivingRecord, bins: tuple[float, ...] = SPEED_BINS) -> Array:
    """Fractions of valid steps per speed bin [m/s]."""
    return histogram(record.speed, record.valid, bins)


def acceleration_histogram(
    record: DrivingRecord, bins: tuple[float, ...] = ACCELERATION_BINS
) -> Array:
    """Fractions of valid steps per |acceleration| bin [m/s2] (by default below 0.28,
    0.28-1.23, 1.23-2.12 and above 2.12)."""
    return histogram(jnp.abs(record.acceleration), record.valid, bins)


def jerk_histogram(
    record: DrivingRecord, period: float, bins: tuple[float, ...] = JERK_BINS
) -> Array:
    """Fractions of consecutive valid step pairs per |jerk| bin [m/s3], jerk being the
    change of acceleration over one env step of `period` [s]."""
    jerk = jnp.abs(record.acceleration[1:] - record.acceleration[:-1]) / period
    return histogram(jerk, record.valid[1:] & record.valid[:-1], bins)


def _gap_ratio(record: DrivingRecord, rate: Array, bins: tuple[float, ...]) -> dict:
    """front_gap / rate [s] over the valid steps with a vehicle ahead and rate > 0."""
    mask = record.valid & jnp.isfinite(record.front_gap) & (rate > 0)
    ratio = jnp.where(mask, record.front_gap / jnp.where(mask, rate, 1.0), 0.0)
    return {
        "mean": _masked_mean(ratio, mask),
        "histogram": histogram(ratio, mask, bins),
        "fraction_of_steps": jnp.sum(mask) / jnp.maximum(jnp.sum(record.valid), 1),
    }


def time_headway(record: DrivingRecord, bins: tuple[float, ...] = HEADWAY_BINS) -> dict:
    """Time headway gap / speed [s] over the valid steps with a vehicle ahead and a
    positive speed: {"mean", "histogram" (len(bins) + 1,), "fraction_of_steps"}."""
    return _gap_ratio(record, record.speed, bins)


def time_to_collision(record: DrivingRecord, bins: tuple[float, ...] = TTC_BINS) -> dict:
    """Time to collision gap / closing speed [s] over the valid steps closing in on a
    vehicle ahead: {"mean", "histogram" (len(bins) + 1,), "fraction_of_steps"}."""
    return _gap_ratio(record, record.closing_speed, bins)


def neighbour_distance(record: DrivingRecord) -> Array:
    """Mean distance [m] to the nearest vehicle over the valid steps that have one."""
    mask = record.valid & jnp.isfinite(record.nearest_distance)
    return _masked_mean(record.nearest_distance, mask)


def density(record: DrivingRecord) -> Array:
    """Mean number of vehicles per km around the ego (within `DENSITY_RADIUS`, both
    ways) over the valid steps."""
    per_km = record.neighbours / (2 * DENSITY_RADIUS / 1000)
    return _masked_mean(per_km, record.valid)


@functools.partial(jax.jit, static_argnames="period")
def summarize(record: DrivingRecord, period: float) -> dict:
    """Every metric of a rollout (`period`: env step period [s]), as one dict of arrays."""
    return {
        "completion_rate": completion_rate(record),
        "collision_rate": collision_rate(record),
        "off_road_rate": off_road_rate(record),
        "collision_types": collision_types(record),
        "mean_speed": _masked_mean(record.speed, record.valid),
        "speed_histogram": speed_histogram(record),
        "acceleration_histogram": acceleration_histogram(record),
        "mean_abs_acceleration": _masked_mean(jnp.abs(record.acceleration), record.valid),
        "jerk_histogram": jerk_histogram(record, period),
        "time_headway": time_headway(record),
        "time_to_collision": time_to_collision(record),
        "neighbour_distance": neighbour_distance(record),
        "density": density(record),
    }
