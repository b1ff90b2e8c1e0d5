"""Static configuration and dynamic parameters: `EnvConfig`, what sets shapes or Python
control flow (never traced), and `EnvParams`, the floats that can be changed or vmapped
without retracing (`replace` checks and casts every new value). They are built from
highway-env config dicts by `jaxhighway.config_params`.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax import Array

from jaxhighway.behaviors import BehaviorParams
from jaxhighway.observation_config import GrayscaleConfig
from jaxhighway.utils import float_dtype


@dataclasses.dataclass(frozen=True)
class OccupancyGridConfig:
    """The OccupancyGrid observation's options (static), resolved from highway-env's keys.

    Attributes:
        features: layer names, in layer order: vehicle features of `Vehicle.to_dict`
            (`presence`, `x`, `y`, `vx`, `vy`, `heading`, `cos_h`, `sin_h`, `cos_d`,
            `sin_d`, `long_off`, `lat_off`, `ang_off`) or `on_road`.
        grid_size: ((x_min, x_max), (y_min, y_max)) [m], the grid's extent around the
            observer (along its own axes with `align_to_vehicle_axes`).
        grid_step: (step_x, step_y) [m], the cell size.
        features_range: ((name, lo, hi), ...): the features mapped from [lo, hi] to
            [-1, 1], as resolved (highway-env's default: vx and vy in [-80, 80] m/s).
        align_to_vehicle_axes: the cells are in the observer's frame (rotated by its
            heading) instead of the world's.
        clip: values clipped to [-1, 1].
        as_image: uint8 in [0, 255] (v -> (v + 1) / 2 * 255, truncated) instead of float32.
    """

    features: tuple[str, ...]
    grid_size: tuple[tuple[float, float], tuple[float, float]]
    grid_step: tuple[float, float]
    features_range: tuple[tuple[str, float, float], ...]
    align_to_vehicle_axes: bool = False
    clip: bool = True
    as_image: bool = False

    @property
    def cells(self) -> tuple[int, int]:
        """(nx, ny) = floor((max - min) / step) per axis, as highway-env sizes its grid."""
        size = np.asarray(self.grid_size, np.float64)
        step = np.asarray(self.grid_step, np.float64)
        return tuple(int(n) for n in np.floor((size[:, 1] - size[:, 0]) / step))

    @property
    def shape(self) -> tuple[int, int, int]:
        """(num_features, nx, ny)."""
        return (len(self.features), *self.cells)

    @property
    def ranges(self) -> dict[str, tuple[float, float]]:
        """`features_range` as a dict {name: (lo, hi)}."""
        return {name: (lo, hi) for name, lo, hi in self.features_range}


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Static configuration: everything that sets a shape or Python control flow.

    Attributes:
        env_id: "highway-v0" or "highway-fast-v0".
        lanes_count: number of lanes (lane 0 at y = 0, lane k at y = 4k).
        vehicles_count: number of traffic (IDM) vehicles.
        controlled_vehicles: number of controlled (MDP) vehicles, K.
        simulation_frequency, policy_frequency: [Hz].
        traffic_check_collisions: False in highway-fast-v0 (traffic pairs never tested).
        multi_agent_action, multi_agent_observation: whether a leading agent axis is used.
        multi_agent_termination: "agent_0", "any" or "all".
        lateral, longitudinal: DiscreteMetaAction axes.
        num_target_speeds: length of the MDP `target_speeds` grid.
        obs_features: Kinematics feature names, in column order.
        obs_vehicles_count: rows of the Kinematics observation.
        features_range: ((name, lo, hi), ...) or None for highway-env's lazy default.
        absolute, normalize, clip, see_behind, observe_intentions, include_obstacles:
            Kinematics options.
        controlled_slots: slots of the controlled vehicles where a scenario places them
            (road networks: first); None for the highway's interleaved spawn order.
        observer_x_lane: ExitObservation's lane: the observer's row holds its s on this
            lane (global lane id) instead of its x; -1 for Kinematics.
        obs_type: "Kinematics" (also ExitObservation), "TimeToCollision" (whose grid
            has `ttc_bins` time bins) or "OccupancyGrid" (options in `occupancy_grid`);
            "LidarObservation" (`lidar_cells`, `lidar_range`, `lidar_normalize`) or
            "GrayscaleObservation" (options in `grayscale`; `jaxhighway.grayscale`
            wraps the env); for the last four the Kinematics fields hold their defaults.
        occupancy_grid: the OccupancyGrid options, None for the other types.
        grayscale: the GrayscaleObservation options, None for the other types.
        mixed_traffic: traffic other than IDMVehicle (`jaxhighway.behaviors`): every
            vehicle carries a behaviour row and its model is selected per row.
        action_type: "DiscreteMetaAction" (MDP vehicles), "ContinuousAction" or
            "DiscreteAction" (kinematic vehicles driven by acceleration and steering;
            `jaxhighway.continuous_actions`).
        acceleration_range, steering_range: [m/s2], [rad] the commands of actions -1 and 1.
        speed_range: (min, max) speeds [m/s] of the controlled vehicles, or None
            (Vehicle.MIN_SPEED, MAX_SPEED).
        action_clip: actions are clipped to [-1, 1] first.
        actions_per_axis: DiscreteAction's grid size per axis.
        dynamical: the kinematic controlled vehicles are BicycleVehicles
            (`jaxhighway.bicycle`).
    """

    env_id: str
    lanes_count: int
    vehicles_count: int
    controlled_vehicles: int
    simulation_frequency: int
    policy_frequency: int
    traffic_check_collisions: bool
    multi_agent_action: bool
    multi_agent_observation: bool
    multi_agent_termination: str
    lateral: bool
    longitudinal: bool
    num_target_speeds: int
    obs_features: tuple[str, ...]
    obs_vehicles_count: int
    features_range: tuple[tuple[str, float, float], ...] | None
    absolute: bool
    normalize: bool
    clip: bool
    see_behind: bool
    observe_intentions: bool
    include_obstacles: bool = True
    controlled_slots: tuple[int, ...] | None = None
    observer_x_lane: int = -1
    obs_type: str = "Kinematics"
    ttc_bins: int = 0
    occupancy_grid: OccupancyGridConfig | None = None
    grayscale: GrayscaleConfig | None = None
    lidar_cells: int = 16
    lidar_range: float = 60.0
    lidar_normalize: bool = True
    mixed_traffic: bool = False
    action_type: str = "DiscreteMetaAction"
    acceleration_range: tuple[float, float] = (-5.0, 5.0)
    steering_range: tuple[float, float] = (-np.pi / 4, np.pi / 4)
    speed_range: tuple[float, float] | None = None
    action_clip: bool = True
    actions_per_axis: int = 3
    dynamical: bool = False

    @property
    def single_observation_shape(self) -> tuple[int, ...]:
        """One agent's observation shape."""
        if self.obs_type == "TimeToCollision":
            return (3, 3, self.ttc_bins)
        if self.obs_type == "OccupancyGrid":
            return self.occupancy_grid.shape
        if self.obs_type == "LidarObservation":
            return (self.lidar_cells, 2)
        if self.obs_type == "GrayscaleObservation":
            return self.grayscale.shape
        return (self.obs_vehicles_count, len(self.obs_features))

    @property
    def observation_bounds(self) -> tuple[float, float]:
        """highway-env's observation space bounds (Kinematics and OccupancyGrid:
        unbounded, as their Boxes; TimeToCollision [0, 1]; OccupancyGrid `as_image`
        [0, 255]; LidarObservation [-1, 1], or +-maximum_range without `normalize`: the
        relative speeds may exceed it, as in highway-env; GrayscaleObservation [0, 255])."""
        if self.obs_type == "TimeToCollision":
            return (0.0, 1.0)
        if self._uint8_observation:
            return (0.0, 255.0)
        if self.obs_type == "LidarObservation":
            high = 1.0 if self.lidar_normalize else self.lidar_range
            return (-high, high)
        return (-float("inf"), float("inf"))

    @property
    def observation_dtype(self) -> np.dtype:
        """The observation's dtype, highway-env's: float32, or uint8 for an OccupancyGrid
        `as_image` and a GrayscaleObservation."""
        return np.dtype(np.uint8 if self._uint8_observation else np.float32)

    @property
    def _uint8_observation(self) -> bool:
        if self.obs_type == "GrayscaleObservation":
            return True
        return self.obs_type == "OccupancyGrid" and self.occupancy_grid.as_image

    @property
    def num_vehicles(self) -> int:
        """Total vehicle slots N = controlled + traffic."""
        return self.controlled_vehicles + self.vehicles_count

    @property
    def n_frames(self) -> int:
        """Integration frames per env step (floor division, as highway-env)."""
        return int(self.simulation_frequency // self.policy_frequency)

    @property
    def dt(self) -> float:
        """Integration step [s]."""
        return 1 / self.simulation_frequency

    @property
    def continuous_action(self) -> bool:
        """The controlled vehicles are kinematic Vehicles (ContinuousAction, DiscreteAction)."""
        return self.action_type != "DiscreteMetaAction"

    @property
    def action_size(self) -> int:
        """ContinuousAction's vector length: 2 (acceleration, steering) or 1."""
        return 2 if (self.lateral and self.longitudinal) else 1

    @property
    def num_actions(self) -> int:
        """Size of the discrete action space (DiscreteMetaAction, DiscreteAction).

        Raises:
            ValueError: with ContinuousAction, whose actions are vectors.
        """
        if self.action_type == "ContinuousAction":
            raise ValueError(
                "ContinuousAction has no discrete actions: its actions are vectors of "
                f"{self.action_size} numbers in [-1, 1] (env.action_shape)"
            )
        if self.action_type == "DiscreteAction":
            return self.actions_per_axis**self.action_size
        return 5 if (self.lateral and self.longitudinal) else 3

    @property
    def controlled_index(self) -> tuple[int, ...]:
        """Slot of each controlled vehicle in `road.vehicles` order (interleaved spawn on
        the highway)."""
        if self.controlled_slots is not None:
            return self.controlled_slots
        bins = near_split(self.vehicles_count, self.controlled_vehicles)
        starts = np.cumsum([0] + [b + 1 for b in bins[:-1]])
        return tuple(int(s) for s in starts)


@struct.dataclass
class IDMParams:
    """IDM constants (vehicle/behavior.py::IDMVehicle)."""

    acc_max: Array  # [m/s2] final clip of the IDM command
    comfort_acc_max: Array  # [m/s2]
    comfort_acc_min: Array  # [m/s2]
    distance_wanted: Array  # [m]
    time_wanted: Array  # [s]
    delta_range: Array  # (2,) range of the per-vehicle exponent drawn at reset


@struct.dataclass
class MOBILParams:
    """MOBIL lane-change constants (vehicle/behavior.py::IDMVehicle)."""

    politeness: Array  # in [0, 1]
    lane_change_min_acc_gain: Array  # [m/s2]
    lane_change_max_braking_imposed: Array  # [m/s2]
    lane_change_delay: Array  # [s]


@struct.dataclass
class EnvParams:
    """Dynamic parameters: change or vmap them without retracing.

    Attributes:
        duration: episode time limit [s].
        ego_spacing: spawn gap factor of controlled vehicles.
        vehicles_density: traffic density (spawn gap factor 1/density).
        initial_lane_id: spawn lane of controlled vehicles, -1 for uniform random.
        collision_reward, right_lane_reward, high_speed_reward, lane_change_reward:
            reward weights (lane_change_reward is unused, as in highway-env).
        reward_speed_range: (2,) forward speeds mapped to [0, 1] [m/s].
        normalize_reward: map the reward to [0, 1].
        offroad_terminal: terminate when the vehicle leaves the road.
        target_speeds: (num_target_speeds,) MDPVehicle speed grid [m/s].
        speed_limit: lane speed limit [m/s] (traffic spawn speeds, IDM target clip).
        idm, mobil: traffic behaviour constants (IDMVehicle's).
        behavior: the traffic models' class mixture and constants
            (`behaviors.BehaviorParams`), None where all traffic is IDMVehicle.
        policy_frequency: [Hz], static (not a leaf): the env step period, for
            `max_steps_in_episode`.

    `replace` casts new values to the dtype of the field they replace (so
    `params.replace(duration=10.0)` does not retrace a jitted function) and refuses a
    vector field of another length (`target_speeds` must keep the config's grid size) or
    a concrete non-finite value. Leading batch axes (for `vmap`) are allowed.
    """

    duration: Array
    ego_spacing: Array
    vehicles_density: Array
    initial_lane_id: Array
    collision_reward: Array
    right_lane_reward: Array
    high_speed_reward: Array
    lane_change_reward: Array
    reward_speed_range: Array
    normalize_reward: Array
    offroad_terminal: Array
    target_speeds: Array
    speed_limit: Array
    idm: IDMParams
    mobil: MOBILParams
    policy_frequency: float = struct.field(pytree_node=False, default=1)
    behavior: BehaviorParams | None = None

    @property
    def max_steps_in_episode(self) -> Array:
        """Env steps after which the time limit truncates the episode (int32; gymnax's
        name, read by gymnax clients).

        Counted as the env counts: time accumulates 1 / policy_frequency per step in the
        params' dtype until time >= duration (so not always ceil(duration x
        policy_frequency): at 5 Hz, 25 float32 steps make 4.9999995 s < 5 s).
        `replace(max_steps_in_episode=k)` sets `duration` to the time after k steps.
        """
        return steps_until(self.duration, self.policy_frequency)

    def time_after(self, steps: Array) -> Array:
        """Time [s] after `steps` env steps, accumulated as the env accumulates it."""
        return time_after(steps, self.duration.dtype, self.policy_frequency)


def steps_until(duration: Array, policy_frequency: float) -> Array:
    """Env steps until the accumulated time reaches `duration` (int32, any shape)."""
    period = 1 / policy_frequency
    zero = jnp.zeros_like(duration)

    def not_truncated(carry):
        return jnp.any(carry[0] < duration)

    def step(carry):
        time, steps = carry
        running = time < duration
        return jnp.where(running, time + period, time), steps + running

    return jax.lax.while_loop(not_truncated, step, (zero, zero.astype(jnp.int32)))[1]


def time_after(steps: Array, dtype, policy_frequency: float) -> Array:
    """Time [s] after `steps` env steps, accumulated in `dtype` as the env does."""
    period = 1 / policy_frequency
    steps = jnp.asarray(steps, jnp.int32)

    def step(k, time):
        return jnp.where(k < steps, time + period, time)

    zero = jnp.zeros(steps.shape, dtype)
    return jax.lax.fori_loop(0, jnp.max(steps), step, zero)


# Fields whose last axis is part of the value (its length is fixed by the config).
VECTOR_FIELDS = (
    "reward_speed_range", "target_speeds", "delta_range", "mixture", "acceleration",
    "steering", "acceleration_range", "steering_range", "linear_time_wanted",
    "linear_min_acc_gain",
)  # fmt: skip


def _checked_replace(self, **updates):
    """`dataclasses.replace` with each new value cast to the dtype of the value it replaces
    (see `EnvParams`)."""
    if "max_steps_in_episode" in updates:
        if "duration" in updates:
            raise ValueError("replace either duration or max_steps_in_episode, not both")
        updates = dict(updates)
        updates["duration"] = self.time_after(updates.pop("max_steps_in_episode"))
    cast = {}
    for name, value in updates.items():
        if name == "lanes":
            value.check_centre_groups()
        old = getattr(self, name)
        if name not in {f.name for f in dataclasses.fields(self)} or not hasattr(old, "dtype"):
            cast[name] = value  # nested params and static fields: as given
            continue
        new = jnp.asarray(value, old.dtype)
        if name in VECTOR_FIELDS and (new.ndim < 1 or new.shape[-1] != old.shape[-1]):
            raise ValueError(
                f"params.{name} must keep its last axis of length {old.shape[-1]} (set by the "
                f"config); got shape {new.shape}"
            )
        concrete_float = not isinstance(new, jax.core.Tracer) and jnp.issubdtype(
            new.dtype, jnp.floating
        )
        if concrete_float and not np.all(np.isfinite(np.asarray(new))):
            raise ValueError(f"params.{name} must be finite; got {value!r}")
        if concrete_float and name == "delta_range" and np.any(np.diff(np.asarray(new)) < 0):
            # highway-env's uniform(low, high) raises for high < low.
            raise ValueError(
                f"params.delta_range must be [low, high] with low <= high; got {value!r}"
            )
        if (
            concrete_float
            and name == "mixture"
            and not (np.all(np.asarray(new) >= 0) and np.all(np.sum(np.asarray(new), -1) > 0))
        ):
            raise ValueError(
                f"params.behavior.mixture must be weights >= 0 with a positive sum; got {value!r}"
            )
        cast[name] = new
    return dataclasses.replace(self, **cast)


for _cls in (IDMParams, MOBILParams, EnvParams, BehaviorParams):
    _cls.replace = _checked_replace


def near_split(x: int, num_bins: int) -> list[int]:
    """Split `x` into `num_bins` near-equal bins, larger bins first.

    Source: highway_env/utils.py::near_split
    """
    quotient, remainder = divmod(x, num_bins)
    return [quotient + 1] * remainder + [quotient] * (num_bins - remainder)


def idm_defaults() -> IDMParams:
    """IDMVehicle's class constants (vehicle/behavior.py), in the simulator's dtype."""
    f = float_dtype()
    return IDMParams(
        acc_max=jnp.asarray(6.0, f),
        comfort_acc_max=jnp.asarray(3.0, f),
        comfort_acc_min=jnp.asarray(-5.0, f),
        distance_wanted=jnp.asarray(10.0, f),
        time_wanted=jnp.asarray(1.5, f),
        delta_range=jnp.asarray([3.5, 4.5], f),
    )


def mobil_defaults() -> MOBILParams:
    """IDMVehicle's MOBIL class constants (vehicle/behavior.py), in the simulator's dtype."""
    f = float_dtype()
    return MOBILParams(
        politeness=jnp.asarray(0.0, f),
        lane_change_min_acc_gain=jnp.asarray(0.2, f),
        lane_change_max_braking_imposed=jnp.asarray(2.0, f),
        lane_change_delay=jnp.asarray(1.0, f),
    )
