"""Read a highway-env env's full state into jaxhighway (env, params, state)."""

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import jaxhighway
from jaxhighway.behaviors import IDM, Behavior, class_id, stack_rows
from jaxhighway.bicycle import BicycleState
from jaxhighway.params import EnvParams
from jaxhighway.routes import Route, route_from_lists
from jaxhighway.scenarios.placement import with_absent_slots
from jaxhighway.straight_road_env import HighwayEnv
from jaxhighway.types import EnvState, Vehicles
from jaxhighway.utils import float_dtype

HIGHWAY_ENV_IDS = {
    "HighwayEnv": "highway-v0",
    "HighwayEnvFast": "highway-fast-v0",
    "MergeEnv": "merge-v0",
    "ConnectedLaneMergeEnv": "merge-v1",
    "MergeGenericEnv": "merge-generic-v0",
    "ConnectedLaneMergeGenericEnv": "merge-generic-v1",
    "RoundaboutGenericEnv": "roundabout-generic-v0",
    "ConnectedLaneRoundaboutGenericEnv": "roundabout-generic-v1",
    "RoundaboutEnv": "roundabout-v0",
    "ConnectedLaneRoundaboutEnv": "roundabout-v1",
    "ExitEnv": "exit-v0",
    "ConnectedLaneExitEnv": "exit-v1",
    "TwoWayEnv": "two-way-v0",
    "UTurnEnv": "u-turn-v0",
    "ConnectedLaneUTurnEnv": "u-turn-v1",
}


def env_id_of(hw_env: Any) -> str:
    """The jaxhighway env id matching a highway-env env instance."""
    name = type(hw_env.unwrapped).__name__
    if name not in HIGHWAY_ENV_IDS:
        raise ValueError(
            f"unsupported highway-env class {name}; supported: {list(HIGHWAY_ENV_IDS)}"
        )
    return HIGHWAY_ENV_IDS[name]


def user_config(hw_env: Any) -> dict:
    """highway-env's resolved config (jaxhighway accepts every key of it)."""
    return dict(hw_env.unwrapped.config)


def lane_ids(hw_env: Any) -> dict[tuple, int]:
    """highway-env's lane index (from, to, id) -> jaxhighway's lane id (graph order)."""
    graph = hw_env.unwrapped.road.network.graph
    names = [(f, t, i) for f, tos in graph.items() for t, lanes in tos.items()
             for i in range(len(lanes))]  # fmt: skip
    return {name: k for k, name in enumerate(names)}


def vehicles_from_highway_env(
    hw_env: Any,
    route_length: int | None = None,
    num_slots: int | None = None,
    mixed: bool = False,
) -> Vehicles:
    """Every vehicle of `road.vehicles`, in order, as a `Vehicles` pytree; with their
    routes (padded to `route_length` elements, default the longest) where some vehicle
    has one. With `num_slots`, absent slots (`Vehicles.present`, see
    `with_absent_slots`) pad it to that many vehicles. With `mixed`, each vehicle's
    traffic model (`Vehicles.behavior`) is read from its class and class attributes."""
    from highway_env.vehicle.controller import MDPVehicle

    u = hw_env.unwrapped
    ids = lane_ids(hw_env)

    def lane(index):
        return ids[(index[0], index[1], int(index[2]))]

    f = float_dtype()
    rows = u.road.vehicles
    controlled = {id(v) for v in u.controlled_vehicles}

    def arr(values, dtype):
        return jnp.asarray(np.asarray(values), dtype)

    impacts = [v.impact if v.impact is not None else np.zeros(2) for v in rows]
    vehicles = Vehicles(
        position=arr([v.position for v in rows], f),
        heading=arr([v.heading for v in rows], f),
        speed=arr([v.speed for v in rows], f),
        lane_index=arr([lane(v.lane_index) for v in rows], jnp.int32),
        # A plain kinematic Vehicle (ContinuousAction, DiscreteAction) has no target.
        target_lane_index=arr(
            [lane(v.target_lane_index) if hasattr(v, "target_lane_index") else -1 for v in rows],
            jnp.int32,
        ),
        target_speed=arr([getattr(v, "target_speed", 0.0) for v in rows], f),  # IDM's default
        speed_index=arr(
            [int(v.speed_index) if isinstance(v, MDPVehicle) else 0 for v in rows], jnp.int32
        ),
        timer=arr([getattr(v, "timer", 0.0) if id(v) not in controlled else 0.0 for v in rows], f),
        delta=arr([getattr(v, "DELTA", 0.0) if id(v) not in controlled else 0.0 for v in rows], f),
        crashed=arr([v.crashed for v in rows], bool),
        impact=arr(impacts, f),
        has_impact=arr([v.impact is not None for v in rows], bool),
        check_collisions=arr([v.check_collisions for v in rows], bool),
        is_controlled=arr([id(v) in controlled for v in rows], bool),
        route=_routes(hw_env, route_length),
        behavior=behaviors_from_highway_env(hw_env) if mixed else None,
        dynamics=_bicycle_states(rows, f),
    )
    if num_slots is None:
        return vehicles
    n = len(rows)
    if num_slots < n:
        raise ValueError(f"highway-env has {n} vehicles, more than the env's {num_slots} slots")
    vehicles = jax.tree.map(lambda a: a[np.minimum(np.arange(num_slots), n - 1)], vehicles)
    return with_absent_slots(vehicles, jnp.arange(num_slots) < n)


def behaviors_from_highway_env(hw_env: Any) -> Behavior:
    """Each vehicle's class id and model parameters, as its (possibly randomised)
    attributes hold them; controlled vehicles get IDM rows."""
    u = hw_env.unwrapped
    controlled = {id(v) for v in u.controlled_vehicles}
    rows = []
    for v in u.road.vehicles:
        name = type(v).__name__
        kind = class_id(name) if id(v) not in controlled else IDM
        if kind is None:
            raise ValueError(f"vehicle class {name} has no jaxhighway traffic model")
        linear = kind != IDM
        rows.append(dict(
            kind=kind,
            acceleration=np.asarray(v.ACCELERATION_PARAMETERS, np.float64) if linear
            else np.zeros(3),
            steering=np.asarray(v.STEERING_PARAMETERS, np.float64) if linear else np.zeros(2),
            time_wanted=float(getattr(v, "TIME_WANTED", 1.5)),
            lane_change_min_acc_gain=float(getattr(v, "LANE_CHANGE_MIN_ACC_GAIN", 0.2)),
        ))  # fmt: skip
    return stack_rows(rows)


def _bicycle_states(rows: list, dtype) -> BicycleState | None:
    """The BicycleVehicles' lateral speed and yaw rate (0 for other vehicles), or None
    where the road has none."""
    from highway_env.vehicle.dynamics import BicycleVehicle

    if not any(isinstance(v, BicycleVehicle) for v in rows):
        return None
    return BicycleState(
        lateral_speed=jnp.asarray([float(getattr(v, "lateral_speed", 0.0)) for v in rows], dtype),
        yaw_rate=jnp.asarray([float(getattr(v, "yaw_rate", 0.0)) for v in rows], dtype),
    )


def _routes(hw_env: Any, length: int | None) -> Route | None:
    """The vehicles' routes, or None where no vehicle of the road has one."""
    u = hw_env.unwrapped
    routes = [list(getattr(v, "route", None) or []) for v in u.road.vehicles]
    if not any(routes):
        return None
    roads = tuple(dict.fromkeys((f, t) for f, t, _ in lane_ids(hw_env)))
    return route_from_lists(roads, routes, length or max(len(r) for r in routes))


def state_from_highway_env(
    hw_env: Any,
    route_length: int | None = None,
    num_slots: int | None = None,
    mixed: bool = False,
) -> EnvState:
    """The `EnvState` of a highway-env env (vehicles in `road.vehicles` order, padded
    with absent slots to `num_slots` if given, time, steps; behaviour rows with
    `mixed`)."""
    u = hw_env.unwrapped
    return EnvState(
        vehicles=vehicles_from_highway_env(hw_env, route_length, num_slots, mixed),
        time=jnp.asarray(u.time, float_dtype()),
        steps=jnp.asarray(u.steps, jnp.int32),
    )


def behaviour_params(hw_env: Any, params: EnvParams) -> EnvParams:
    """`params` with the traffic class's IDM/MOBIL constants and the lane speed limit that
    the highway-env env actually uses (class attributes a user may have changed)."""
    from highway_env import utils
    from highway_env.vehicle.behavior import IDMVehicle, LinearVehicle

    u = hw_env.unwrapped
    traffic = utils.class_from_path(u.config["other_vehicles_type"])
    if issubclass(traffic, LinearVehicle):  # its own constants are in the behaviour rows
        traffic = IDMVehicle
    if isinstance(params, EnvParams):
        lane = u.road.network.get_lane(("0", "1", 0))  # the straight road's lanes share one
        params = params.replace(speed_limit=lane.speed_limit)
    else:  # a road network: per-lane limits, obstacles, the fixed IDM exponent
        lanes = [lane for _, tos in u.road.network.graph.items() for _, ls in tos.items()
                 for lane in ls]  # fmt: skip
        obstacles = u.road.objects
        params = params.replace(
            lanes=params.lanes.replace(
                speed_limit=jnp.asarray(
                    [lane.speed_limit for lane in lanes], params.lanes.speed_limit.dtype
                ),
            ),
            obstacles=params.obstacles.replace(
                position=jnp.asarray(
                    np.array([o.position for o in obstacles]).reshape(-1, 2), float_dtype()
                ),
                heading=jnp.asarray([o.heading for o in obstacles], float_dtype()),
            ),
            spawn={**params.spawn, "delta": jnp.asarray(traffic.DELTA, float_dtype())},
        )
    return params.replace(
        idm=params.idm.replace(
            acc_max=traffic.ACC_MAX,
            comfort_acc_max=traffic.COMFORT_ACC_MAX,
            comfort_acc_min=traffic.COMFORT_ACC_MIN,
            distance_wanted=traffic.DISTANCE_WANTED,
            time_wanted=traffic.TIME_WANTED,
            delta_range=list(traffic.DELTA_RANGE),
        ),
        mobil=params.mobil.replace(
            politeness=traffic.POLITENESS,
            lane_change_min_acc_gain=traffic.LANE_CHANGE_MIN_ACC_GAIN,
            lane_change_max_braking_imposed=traffic.LANE_CHANGE_MAX_BRAKING_IMPOSED,
            lane_change_delay=traffic.LANE_CHANGE_DELAY,
        ),
    )


def from_highway_env(
    hw_env: Any, checked: bool = False, bit_exact: bool = False
) -> tuple[HighwayEnv, EnvParams, EnvState]:
    """Build the jaxhighway env, params and state that mirror a highway-env env.

    `checked` and `bit_exact` are passed to `jaxhighway.make`; the params carry the
    IDM/MOBIL constants of highway-env's traffic class as they are (`behaviour_params`).

    Works after `reset` or mid-episode. Vehicles are in `road.vehicles` order, so
    `env.step_env(key, state, action, params)` and `hw_env.step(action)` describe the
    same transition.

    Raises:
        ValueError: if the controlled vehicles are not at the slots jaxhighway's spawn
            layout puts them (interleaved creation order).
    """
    u = hw_env.unwrapped
    env, params = jaxhighway.make(
        env_id_of(hw_env), user_config(hw_env), checked=checked, bit_exact=bit_exact
    )
    if hasattr(env, "spec"):
        names = tuple(lane_ids(hw_env))
        if names != env.spec.names:
            raise ValueError(f"road lanes {names} differ from jaxhighway's {env.spec.names}")
    slots = [u.road.vehicles.index(v) for v in u.controlled_vehicles]
    if tuple(slots) != tuple(env.controlled):
        raise ValueError(f"controlled vehicles at slots {slots}, expected {tuple(env.controlled)}")
    table = getattr(env, "route_table", None)
    length = None if table is None else table.roads.shape[-1]
    slots = env.env_config.num_vehicles if getattr(env, "partial_spawn", False) else None
    state = state_from_highway_env(hw_env, length, slots, env.env_config.mixed_traffic)
    if env.env_config.obs_type == "GrayscaleObservation":
        state = with_highway_env_frames(hw_env, state)
    return env, behaviour_params(hw_env, params), state


def with_highway_env_frames(hw_env: Any, state: EnvState) -> EnvState:
    """`state` with the frame stack of highway-env's GrayscaleObservation(s)."""
    from jaxhighway.grayscale import GrayscaleState

    observation = hw_env.unwrapped.observation_type
    agents = getattr(observation, "agents_observation_types", None)
    frames = np.stack([o.obs for o in agents]) if agents is not None else observation.obs
    return GrayscaleState(vehicles=state.vehicles, time=state.time, steps=state.steps,
                          frames=jnp.asarray(frames, jnp.uint8))  # fmt: skip
