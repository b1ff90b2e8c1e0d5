"""ContinuousAction and DiscreteAction: controlled vehicles that are plain kinematic
Vehicles, driven by (acceleration, steering) commands. Port of
highway_env/envs/common/action.py::ContinuousAction, DiscreteAction and
highway_env/vehicle/kinematics.py::Vehicle.act, clip_actions (highway-env 1.12.1).

An action in [-1, 1] per axis (acceleration first) is mapped linearly onto
`acceleration_range` [m/s2] and `steering_range` [rad] once per env step and held over its
frames. Two details of highway-env are kept because they change trajectories:

- `Vehicle.clip_actions` writes the clipped acceleration back into the stored action, so
  once a vehicle passes its speed limit in a frame, the rest of the env step keeps the
  clipped (smaller) acceleration even after the speed is back within the limit; the frame
  loop carries the command for this (`clip_command`).
- The map runs in the action's own dtype (NumPy 2 keeps float32 with Python scalars), and
  only then is it converted to the simulator's float (`float(...)` in clip_actions).

A plain Vehicle has no target lane: its `target_lane_index` is -1 (`NO_TARGET_LANE`), which
also keeps it out of MOBIL's "someone is already changing into my lane" test, as
highway-env's `isinstance(v, ControlledVehicle)` does, and the right-lane reward reads its
current lane. Nor has it a target speed: the traffic's IDM reads 0 for it
(`as_kinematic_controlled`).
"""

import itertools

import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxhighway.actions import IDLE_ID, action_ids
from jaxhighway.bicycle import BicycleState
from jaxhighway.constants import MAX_SPEED, MIN_SPEED
from jaxhighway.numerics import elementwise
from jaxhighway.params import EnvConfig
from jaxhighway.types import Vehicles

NO_TARGET_LANE = -1


def as_kinematic_controlled(vehicles: Vehicles, config: EnvConfig) -> Vehicles:
    """`vehicles` with the controlled ones made kinematic Vehicles when the action type
    says so (ContinuousAction, DiscreteAction): no target lane (`NO_TARGET_LANE`) and a
    target speed of 0, which is what the traffic's IDM assumes of a vehicle without one
    (`getattr(ego_vehicle, "target_speed", 0)` in IDMVehicle.acceleration: MOBIL then
    predicts that such a vehicle brakes hard behind a lane changer), and no route (a plain
    Vehicle has no `plan_route_to`: highway-env's scenarios catch its AttributeError).
    Unchanged otherwise."""
    if not config.continuous_action:
        return vehicles
    c = vehicles.is_controlled
    target = jnp.where(c, NO_TARGET_LANE, vehicles.target_lane_index).astype(jnp.int32)
    route = vehicles.route
    if route is not None:  # empty, as a vehicle without a route reads (no road, head 0)
        none = c[:, None]
        route = route.replace(roads=jnp.where(none, -1, route.roads),
                              lane_ids=jnp.where(none, -1, route.lane_ids),
                              head=jnp.where(c, 0, route.head))  # fmt: skip
    dynamics = None
    if config.dynamical:  # BicycleVehicles start without slip or yaw
        dynamics = BicycleState.zeros(c.shape[0], vehicles.speed.dtype)
    return vehicles.replace(
        target_lane_index=target,
        target_speed=jnp.where(c, 0.0, vehicles.target_speed),
        speed_index=jnp.where(c, 0, vehicles.speed_index),  # no speed grid either
        route=route,
        dynamics=dynamics,
    )


def _lmap(xp, v, y: tuple[float, float]):
    """highway_env/utils.py::lmap(v, [-1, 1], y), with the same operation order."""
    return y[0] + (v - (-1)) * (y[1] - y[0]) / (1 - (-1))


def _command(xp, column, output_range: tuple[float, float], clip: bool):
    """One axis of ContinuousAction.get_action: clip to [-1, 1], then lmap onto the range."""
    if clip:
        column = xp.clip(column, -1, 1)
    return _lmap(xp, column, output_range)


def _get_action(xp, action, config: EnvConfig, command=_command):
    """ContinuousAction.get_action: (acceleration, steering) of action vectors (..., size);
    a disabled axis commands 0."""
    enabled = (config.longitudinal, config.lateral)
    ranges = (config.acceleration_range, config.steering_range)
    out, column = [], 0
    for axis in (0, 1):
        if enabled[axis]:
            out.append(command(xp, action[..., column], ranges[axis], config.action_clip))
            column += 1
        else:
            out.append(xp.zeros_like(action[..., 0]))
    return tuple(out)


def discrete_action_table(config: EnvConfig) -> np.ndarray:
    """(num_actions, 2) float64 (acceleration [m/s2], steering [rad]) of each DiscreteAction
    id, computed with NumPy exactly as highway-env does (its float32 grid of the [-1, 1]
    Box, `itertools.product` order: the acceleration index varies slowest).

    Source: highway_env/envs/common/action.py::DiscreteAction.act
    """
    low = np.full(config.action_size, -1.0, np.float32)  # ContinuousAction.space()
    high = np.full(config.action_size, 1.0, np.float32)
    axes = np.linspace(low, high, config.actions_per_axis).T
    rows = []
    for action in itertools.product(*axes):
        acc, steering = _get_action(np, np.asarray(action), config)
        rows.append((float(acc), float(steering)))
    return np.asarray(rows, np.float64)


def commands(action: Array, config: EnvConfig, num_agents: int, dtype, exact: bool):
    """The (acceleration, steering) command of each controlled vehicle for one env step.

    Args:
        action: ContinuousAction: (num_agents, size) with MultiAgentAction, else (size,),
            numbers in [-1, 1] (clipped with `clip`); non-finite entries act as 0.
            DiscreteAction: int ids as DiscreteMetaAction's (`actions.action_ids`), -1
            (invalid) acting as zero acceleration and steering.
        config: static config.
        num_agents: controlled vehicles.
        dtype: the simulator's float dtype.
        exact: NumPy's rounding of the map (a host callback; see `jaxhighway.numerics`).

    Returns:
        (acceleration [m/s2], steering [rad]), (num_agents,) each in `dtype`. Without
        MultiAgentAction only the first vehicle is driven: the others keep the initial
        zero command, as highway-env's other controlled vehicles are never acted on.
    """
    if config.action_type == "DiscreteAction":
        table = jnp.asarray(discrete_action_table(config), dtype)
        ids = jnp.asarray(action, jnp.int32)
        cmd = jnp.where((ids >= 0)[:, None], table[jnp.clip(ids, 0, len(table) - 1)], 0.0)
        acc, steering = cmd[:, 0], cmd[:, 1]
    else:
        action = jnp.asarray(action)
        if not jnp.issubdtype(action.dtype, jnp.floating):
            action = action.astype(dtype)
        action = jnp.where(jnp.isfinite(action), action, 0).reshape(-1, config.action_size)

        def command(xp, column, output_range, clip):
            return elementwise(lambda xp, c: _command(xp, c, output_range, clip), column,
                               exact=exact)  # fmt: skip

        acc, steering = _get_action(jnp, action, config, command)
        acc, steering = acc.astype(dtype), steering.astype(dtype)
    if config.multi_agent_action:
        return jnp.broadcast_to(acc, (num_agents,)), jnp.broadcast_to(steering, (num_agents,))
    zeros = jnp.zeros((num_agents,), dtype)
    return zeros.at[0].set(acc.reshape(-1)[0]), zeros.at[0].set(steering.reshape(-1)[0])


def lane_change_ids(action, config: EnvConfig, num_agents: int) -> Array:
    """(num_agents,) int32: the ids that a scenario's `lane_change_reward` (highway-env's
    `action in [0, 2]`, about the raw action) reads for kinematic controlled vehicles.

    DiscreteAction: the action ids (`actions.action_ids`). ContinuousAction with one axis:
    0 or 2 where the raw value equals it, else 1, as `np.array([a]) in [0, 2]`; with two
    axes highway-env raises (an array's truth value is ambiguous) and jaxhighway reads 1
    (no lane change) for each vehicle. Without MultiAgentAction the other vehicles read 1.
    """
    if config.action_type == "DiscreteAction":
        return action_ids(action, config, num_agents)
    action = jnp.asarray(action).reshape(-1, config.action_size)
    if config.action_size == 1:
        a = action[:, 0]
        ids = jnp.where(a == 0, 0, jnp.where(a == 2, 2, IDLE_ID)).astype(jnp.int32)
    else:
        ids = jnp.full(action.shape[:1], IDLE_ID, jnp.int32)
    if config.multi_agent_action:
        return jnp.broadcast_to(ids, (num_agents,))
    return jnp.full((num_agents,), IDLE_ID, jnp.int32).at[0].set(ids[0])


def speed_limits(config: EnvConfig, num_agents: int, dtype) -> tuple[Array, Array]:
    """(min, max) speed [m/s] of each controlled vehicle, (num_agents,) each: `speed_range`
    for the driven ones (ContinuousAction.get_action sets it on them), Vehicle's MIN_SPEED
    and MAX_SPEED otherwise."""
    low, high = jnp.full((num_agents,), MIN_SPEED, dtype), jnp.full((num_agents,), MAX_SPEED, dtype)
    if config.speed_range is None:
        return low, high
    driven = slice(None) if config.multi_agent_action else slice(0, 1)
    return low.at[driven].set(config.speed_range[0]), high.at[driven].set(config.speed_range[1])


def clip_command(
    speed: Array, crashed: Array, acceleration: Array, low: Array, high: Array
) -> Array:
    """The acceleration command after one frame's `Vehicle.clip_actions` (which stores it):
    a crashed vehicle brakes (a = -v); near its speed limits a is capped.

    Args:
        speed, acceleration, low, high: (num_agents,) [m/s], [m/s2], speed limits [m/s].
        crashed: (num_agents,) bool.

    Source: highway_env/vehicle/kinematics.py::Vehicle.clip_actions
    """
    acceleration = jnp.where(crashed, -1.0 * speed, acceleration)
    return jnp.where(
        speed > high,
        jnp.minimum(acceleration, 1.0 * (high - speed)),
        jnp.where(speed < low, jnp.maximum(acceleration, 1.0 * (low - speed)), acceleration),
    )


def vehicle_speed_limits(command, controlled, num_vehicles: int, config: EnvConfig, dtype):
    """(min, max) speed [m/s] of every vehicle, (num_vehicles,) each, for
    `kinematics.step_kinematics`: the command's limits on the controlled vehicles, Vehicle's
    MIN_SPEED and MAX_SPEED elsewhere; None (the class limits) without `speed_range`."""
    if command is None or config.speed_range is None:
        return None
    low = jnp.full((num_vehicles,), MIN_SPEED, dtype).at[controlled].set(command[2])
    return low, jnp.full((num_vehicles,), MAX_SPEED, dtype).at[controlled].set(command[3])


def commanded(v: Vehicles, controlled, command, command_acc, acc: Array, tan_steering: Array):
    """One frame's (acceleration, tan steering, stored acceleration command) with the
    controlled kinematic Vehicles driven by `command` (see `clip_command`).

    Args:
        v: the vehicles before the frame's kinematics.
        controlled: (num_agents,) slots.
        command: `Env._command`'s (acceleration, tan steering, min speed, max speed,
            steering), (num_agents,) each.
        command_acc: (num_agents,) the acceleration command stored by the last frame.
        acc, tan_steering: (num_vehicles,) every vehicle's decisions.
    """
    command_acc = clip_command(v.speed[controlled], v.crashed[controlled], command_acc,
                               command[2], command[3])  # fmt: skip
    tan_steering = tan_steering.at[controlled].set(command[1])
    return acc.at[controlled].set(command_acc), tan_steering, command_acc


def steering_tangent(steering: Array, exact: bool) -> Array:
    """tan of the steering commands (Vehicle.step's `np.tan(delta_f)`)."""
    return elementwise(lambda xp, s: xp.tan(s), steering, exact=exact)


def check_continuous_action(action, config: EnvConfig, num_agents: int) -> None:
    """Raise ValueError unless `action` is a finite real array of an accepted shape
    (host-side, on concrete values)."""
    a = np.asarray(action)
    if config.multi_agent_action:
        shape = (num_agents, config.action_size)
        accepted = {shape, (num_agents * config.action_size,)}
    else:
        shape = (config.action_size,)
        accepted = {shape}
    if a.shape not in accepted or not (np.issubdtype(a.dtype, np.number)):
        raise ValueError(
            f"action of shape {a.shape} and dtype {a.dtype} is not allowed; ContinuousAction "
            f"takes numbers in [-1, 1] of shape {shape}"
        )
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action {a.tolist()!r} is not allowed: it must be finite")
