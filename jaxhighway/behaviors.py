"""Traffic behaviour models: highway-env's IDMVehicle, LinearVehicle, AggressiveVehicle and
DefensiveVehicle, one road mixing them. Port of highway_env/vehicle/behavior.py
(highway-env 1.12.1).

Every traffic vehicle carries a behaviour row (`Behavior`, drawn at reset): its class id
and its own parameters. IDM vehicles use the IDM with their `delta` and `time_wanted`;
the three linear classes replace the IDM acceleration by theta_a . [vt, dv, dp] and the
lane-keeping controller by theta_s . [heading, lateral] features (the kernels are in
`jaxhighway.linear_vehicle`). MOBIL predicts every acceleration with the deciding
vehicle's own model, as highway-env's `self.acceleration(...)` does.

AggressiveVehicle and DefensiveVehicle differ from LinearVehicle in their class parameter
vectors and a MOBIL gain of 1.0; `randomize_behavior` (which highway-v0 calls on every
traffic vehicle) overwrites their parameters with draws from LinearVehicle's ranges, so
on the highway the three differ only in that gain.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax import Array

from jaxhighway.constants import KP_HEADING, KP_LATERAL
from jaxhighway.utils import float_dtype

IDM, LINEAR, AGGRESSIVE, DEFENSIVE = range(4)
CLASS_NAMES = ("IDMVehicle", "LinearVehicle", "AggressiveVehicle", "DefensiveVehicle")
CLASS_PATHS = tuple(f"highway_env.vehicle.behavior.{name}" for name in CLASS_NAMES)

# LinearVehicle's class constants.
LINEAR_ACCELERATION = (0.3, 0.3, 2.0)
LINEAR_STEERING = (KP_HEADING, KP_HEADING * KP_LATERAL)
ACCELERATION_RANGE = np.array(
    [0.5 * np.array(LINEAR_ACCELERATION), 1.5 * np.array(LINEAR_ACCELERATION)]
)
STEERING_RANGE = np.array(
    [np.array(LINEAR_STEERING) - np.array([0.07, 1.5]),
     np.array(LINEAR_STEERING) + np.array([0.07, 1.5])]
)  # fmt: skip
LINEAR_TIME_WANTED = 2.5  # [s]


def _merge_acceleration(gain: float, position_gain: float) -> tuple[float, float, float]:
    """Aggressive/DefensiveVehicle's ACCELERATION_PARAMETERS (MERGE_VEL_RATIO 0.75,
    MERGE_TARGET_VEL 30), in highway-env's operation order."""
    ratio, target = 0.75, 30
    return (gain / ((1 - ratio) * target), gain / (ratio * target), position_gain)


# Rows for the linear classes LINEAR, AGGRESSIVE, DEFENSIVE (class id - 1).
CLASS_ACCELERATION = (
    LINEAR_ACCELERATION,
    _merge_acceleration(0.8, 0.5),
    _merge_acceleration(1.2, 2.0),
)
CLASS_MIN_ACC_GAIN = (0.2, 1.0, 1.0)  # [m/s2] LANE_CHANGE_MIN_ACC_GAIN


@struct.dataclass
class BehaviorParams:
    """The traffic models' parameters (in `EnvParams.behavior`; vmap them freely).

    Attributes:
        mixture: (4,) probability of each class (IDM, Linear, Aggressive, Defensive) for
            each traffic vehicle at reset.
        acceleration: (3, 3) theta_a of the Linear, Aggressive and Defensive classes
            (used where the scenario does not randomise behaviours).
        steering: (3, 2) theta_s of the same classes.
        acceleration_range, steering_range: (2, 3) and (2, 2) [low, high] of
            `randomize_behavior`'s uniform draws (every linear class draws from
            LinearVehicle's ranges, as in highway-env).
        linear_time_wanted: (3,) [s] the linear classes' TIME_WANTED.
        linear_min_acc_gain: (3,) [m/s2] the linear classes' LANE_CHANGE_MIN_ACC_GAIN.
        randomize: () bool, whether the linear classes draw their parameters at reset
            (highway-env's `randomize_behavior`, which highway-v0 calls) or keep their
            class rows (`acceleration`, `steering`), which tells Aggressive from
            Defensive drivers.

    IDM vehicles take `EnvParams.idm` and `EnvParams.mobil`; on a road with mixed
    traffic their time gap and MOBIL gain are copied into their behaviour rows at reset
    (`Behavior`), so change `state.vehicles.behavior` to change them mid-episode.
    """

    mixture: Array
    acceleration: Array
    steering: Array
    acceleration_range: Array
    steering_range: Array
    linear_time_wanted: Array
    linear_min_acc_gain: Array
    randomize: Array


def behavior_params(mixture: tuple[float, ...], randomize: bool = True) -> BehaviorParams:
    """highway-env's class constants, a class mixture (4 fractions summing to 1) and
    whether linear parameters are drawn at reset, in the simulator's dtype."""
    f = float_dtype()
    return BehaviorParams(
        mixture=jnp.asarray(mixture, f),
        acceleration=jnp.asarray(CLASS_ACCELERATION, f),
        steering=jnp.asarray([LINEAR_STEERING] * 3, f),
        acceleration_range=jnp.asarray(ACCELERATION_RANGE, f),
        steering_range=jnp.asarray(STEERING_RANGE, f),
        linear_time_wanted=jnp.full(3, LINEAR_TIME_WANTED, f),
        linear_min_acc_gain=jnp.asarray(CLASS_MIN_ACC_GAIN, f),
        randomize=jnp.asarray(bool(randomize)),
    )


@struct.dataclass
class Behavior:
    """Each vehicle's traffic model, shape (num_vehicles, ...) in `road.vehicles` order.

    Rows of controlled vehicles are IDM rows and never read. Change a row after `reset`
    to give one vehicle its own parameters.

    Attributes:
        kind: (num_vehicles,) int32 class id (IDM, LINEAR, AGGRESSIVE, DEFENSIVE).
        acceleration: (num_vehicles, 3) theta_a (zeros for IDM vehicles).
        steering: (num_vehicles, 2) theta_s (zeros for IDM vehicles).
        time_wanted: (num_vehicles,) [s] desired time gap (IDM gap, linear safe distance,
            the lane-change abort rule).
        lane_change_min_acc_gain: (num_vehicles,) [m/s2] MOBIL's threshold.
    """

    kind: Array
    acceleration: Array
    steering: Array
    time_wanted: Array
    lane_change_min_acc_gain: Array

    @property
    def linear(self) -> Array:
        """(num_vehicles,) bool, a LinearVehicle or subclass."""
        return self.kind != IDM


def draw_behaviors(
    key: Array, is_traffic: Array, params, randomized: Array | None = None
) -> Behavior:
    """Sample every vehicle's class from `params.behavior.mixture` and its parameters:
    uniform in the class ranges with `params.behavior.randomize` (`randomize_behavior`)
    where the scenario randomises that vehicle, the class rows otherwise. In
    distribution; `jaxhighway.seeding` replays highway-env's own draws.

    Args:
        key: PRNG key.
        is_traffic: (num_vehicles,) bool, the slots that get a traffic model.
        params: env params (`behavior`, `idm.time_wanted`, `mobil`).
        randomized: (num_vehicles,) bool, the slots the scenario calls
            `randomize_behavior` on; None: every slot.

    Source: highway_env/vehicle/behavior.py::LinearVehicle.randomize_behavior
    """
    b = params.behavior
    n = is_traffic.shape[0]
    f = b.mixture.dtype
    key_kind, key_a, key_s = jax.random.split(key, 3)
    logits = jnp.log(b.mixture)  # -inf for a class with weight 0: never drawn
    kind = jnp.where(is_traffic, jax.random.categorical(key_kind, logits, shape=(n,)), IDM)
    row = jnp.maximum(kind - 1, 0)
    (a_lo, a_hi), (s_lo, s_hi) = b.acceleration_range, b.steering_range
    drawn_a = a_lo + jax.random.uniform(key_a, (n, 3), f) * (a_hi - a_lo)
    drawn_s = s_lo + jax.random.uniform(key_s, (n, 2), f) * (s_hi - s_lo)
    draw = b.randomize if randomized is None else b.randomize & randomized
    draw = jnp.broadcast_to(draw, (n,))[:, None]
    theta_a = jnp.where(draw, drawn_a, b.acceleration[row])
    theta_s = jnp.where(draw, drawn_s, b.steering[row])
    linear = kind != IDM
    return Behavior(
        kind=kind.astype(jnp.int32),
        acceleration=jnp.where(linear[:, None], theta_a, 0.0).astype(f),
        steering=jnp.where(linear[:, None], theta_s, 0.0).astype(f),
        time_wanted=jnp.where(linear, b.linear_time_wanted[row], params.idm.time_wanted).astype(f),
        lane_change_min_acc_gain=jnp.where(
            linear, b.linear_min_acc_gain[row], params.mobil.lane_change_min_acc_gain
        ).astype(f),
    )


def host_behavior_row(kind: int, rng: np.random.Generator | None, params) -> dict:
    """One vehicle's behaviour row in float64 NumPy, drawing as `randomize_behavior` does
    (`rng`: highway-env's generator, None for the class constants): a linear class draws
    uniform(size=3) then uniform(size=2), before the IDM exponent's draw."""
    b = params.behavior
    if kind == IDM:
        return dict(
            kind=IDM,
            acceleration=np.zeros(3),
            steering=np.zeros(2),
            time_wanted=float(np.asarray(params.idm.time_wanted)),
            lane_change_min_acc_gain=float(np.asarray(params.mobil.lane_change_min_acc_gain)),
        )
    row = kind - 1
    if rng is None:
        theta_a = _host(b.acceleration[row], CLASS_ACCELERATION[row])
        theta_s = _host(b.steering[row], LINEAR_STEERING)
    else:
        a_lo, a_hi = _host(b.acceleration_range, ACCELERATION_RANGE)
        s_lo, s_hi = _host(b.steering_range, STEERING_RANGE)
        theta_a = a_lo + rng.uniform(size=3) * (a_hi - a_lo)
        theta_s = s_lo + rng.uniform(size=2) * (s_hi - s_lo)
    return dict(
        kind=kind,
        acceleration=theta_a,
        steering=theta_s,
        time_wanted=float(_host(b.linear_time_wanted[row], LINEAR_TIME_WANTED)),
        lane_change_min_acc_gain=float(_host(b.linear_min_acc_gain[row], CLASS_MIN_ACC_GAIN[row])),
    )


def _host(value, constant) -> np.ndarray:
    """A parameter in float64: highway-env's constant where the parameter is its rounding
    to the simulator's dtype (float32 params keep the replay exact), else as given."""
    a = np.asarray(value)
    exact = np.asarray(constant, np.float64)
    return exact if np.array_equal(exact.astype(a.dtype), a) else a.astype(np.float64)


def stack_rows(rows: list[dict]) -> Behavior:
    """`Behavior` from per-vehicle rows (`host_behavior_row`), in the simulator's dtype."""
    f = float_dtype()
    return Behavior(
        kind=jnp.asarray([r["kind"] for r in rows], jnp.int32),
        acceleration=jnp.asarray(np.array([r["acceleration"] for r in rows]), f),
        steering=jnp.asarray(np.array([r["steering"] for r in rows]), f),
        time_wanted=jnp.asarray([r["time_wanted"] for r in rows], f),
        lane_change_min_acc_gain=jnp.asarray([r["lane_change_min_acc_gain"] for r in rows], f),
    )


def resolve_traffic(cfg: dict, fail) -> None:
    """Check `other_vehicles_type` and jaxhighway's `other_vehicles_mixture` (in place:
    the mixture becomes a tuple of 4 fractions, or None for one class).

    `other_vehicles_mixture`: None, or a dict {class: weight} over the four classes
    (names such as "LinearVehicle" or highway-env class paths), weights >= 0 with a
    positive sum (normalised to fractions)."""
    vtype = cfg["other_vehicles_type"]
    if not isinstance(vtype, str) or class_id(vtype) is None:
        fail("config", "other_vehicles_type", vtype,
             f"allowed: {list(CLASS_PATHS)} (or their class names)")  # fmt: skip
    randomize = cfg.get("randomize_behavior")
    if randomize is not None and not isinstance(randomize, bool):
        fail("config", "randomize_behavior", randomize, "it must be None, True or False")
    mixture = cfg.get("other_vehicles_mixture")
    if mixture is None:
        return
    if not isinstance(mixture, dict) or not mixture:
        fail("config", "other_vehicles_mixture", mixture,
             "it must be None or a dict {class name: weight >= 0}")  # fmt: skip
    weights = [0.0] * 4
    for name, weight in mixture.items():
        k = class_id(name) if isinstance(name, str) else None
        if k is None:
            fail("other_vehicles_mixture", name, weight,
                 f"unknown class; allowed: {list(CLASS_NAMES)} or {list(CLASS_PATHS)}")  # fmt: skip
        if (
            isinstance(weight, bool)
            or not isinstance(weight, int | float)
            or not (math.isfinite(weight) and weight >= 0)
        ):
            fail("other_vehicles_mixture", name, weight, "a weight must be a finite number >= 0")
        weights[k] += float(weight)
    total = sum(weights)
    if total <= 0:
        fail("config", "other_vehicles_mixture", mixture, "the weights must have a positive sum")
    cfg["other_vehicles_mixture"] = tuple(w / total for w in weights)


def class_id(name: str) -> int | None:
    """The class id of a class name or highway-env path, None if unknown."""
    for k, (short, path) in enumerate(zip(CLASS_NAMES, CLASS_PATHS, strict=True)):
        if name in (short, path):
            return k
    return None


def mixture_of(cfg: dict) -> tuple[float, ...]:
    """The resolved config's class fractions (IDM, Linear, Aggressive, Defensive)."""
    mixture = cfg.get("other_vehicles_mixture")
    if mixture is not None:
        return tuple(mixture)
    one_hot = [0.0] * 4
    one_hot[class_id(cfg["other_vehicles_type"])] = 1.0
    return tuple(one_hot)


def mixed_traffic(cfg: dict) -> bool:
    """Whether a resolved config's traffic is anything but IDMVehicle (static: the
    behaviour rows exist and every vehicle's model is selected per row)."""
    return (
        mixture_of(cfg) != (1.0, 0.0, 0.0, 0.0)
        or cfg.get("other_vehicles_mixture") is not None
        or cfg.get("randomize_behavior") is not None
    )
