"""DiscreteMetaAction for MDP vehicles. Port of highway_env/envs/common/action.py::
DiscreteMetaAction and highway_env/vehicle/controller.py::MDPVehicle.act (highway-env 1.12.1).

Action ids that are not an integer in [0, num_actions) (under jit no error can be raised:
out of range, a non-integral float, NaN) act as IDLE; a checked env raises instead (see
`HighwayEnv`).
"""

import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxhighway.constants import FASTER, IDLE, LANE_LEFT, LANE_RIGHT, SLOWER
from jaxhighway.controller import speed_to_index
from jaxhighway.params import EnvConfig, EnvParams
from jaxhighway.road import is_reachable_from, local_coordinates
from jaxhighway.types import Vehicles


def meta_action_table(config: EnvConfig) -> tuple[int, ...]:
    """Meta action (LANE_LEFT..SLOWER) of each action id of the configured space.

    Source: highway_env/envs/common/action.py::DiscreteMetaAction.ACTIONS_ALL/LAT/LONGI
    """
    if config.lateral and config.longitudinal:
        return (LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER)
    if config.lateral:
        return (LANE_LEFT, IDLE, LANE_RIGHT)
    return (SLOWER, IDLE, FASTER)


IDLE_ID = 1  # the action id of IDLE in every DiscreteMetaAction space (ACTIONS_ALL/LAT/LONGI)


def action_in_range(action: Array, config: EnvConfig) -> Array:
    """Whether each action is an integer id in [0, num_actions) (bool, same shape).

    Floats count when they hold an integral value (3.0), as highway-env's `int(action)`
    of such a float; 3.7, NaN and infinities do not.
    """
    action = jnp.asarray(action)
    valid = (action >= 0) & (action < config.num_actions)
    if jnp.issubdtype(action.dtype, jnp.floating):
        valid = valid & (action == jnp.round(action))
    return valid


def action_ids(action: Array, config: EnvConfig, num_agents: int) -> Array:
    """(num_agents,) int32 action ids of the controlled vehicles, invalid ids as -1.

    `action` is () (every agent, or the only agent) or (num_agents,); with a single-agent
    action space and several controlled vehicles, highway-env's DiscreteMetaAction drives
    only the first one and the others keep their targets (`act(None)`), which is IDLE.

    Raises:
        ValueError: `action` of another shape, or not numeric (static checks, so they
            also run under jit).
    """
    action = jnp.asarray(action)
    error = action_type_error(action.shape, action.dtype, config, num_agents)
    if error:
        raise ValueError(error)
    ids = jnp.where(action_in_range(action, config), action, -1).astype(jnp.int32)
    if config.multi_agent_action:
        return jnp.broadcast_to(ids, (num_agents,))
    return jnp.full((num_agents,), IDLE_ID, jnp.int32).at[0].set(ids.reshape(()))


def action_type_error(shape, dtype, config: EnvConfig, num_agents: int) -> str | None:
    """Why an action of this shape and dtype is refused, or None if it is accepted.

    Accepted: numbers or bools of shape (num_agents,) or () with MultiAgentAction, else
    () or (1,).
    """
    shapes = ((num_agents,), ()) if config.multi_agent_action else ((), (1,))
    numeric = np.issubdtype(dtype, np.number) or np.dtype(dtype) == np.bool_
    if tuple(shape) in shapes and numeric:
        return None
    return (
        f"action of shape {tuple(shape)} and dtype {np.dtype(dtype)} is not allowed; "
        f"expected integer ids in [0, {config.num_actions - 1}] of shape "
        f"{' or '.join(str(s) for s in shapes)}"
    )


def check_action(action, config: EnvConfig, num_agents: int) -> None:
    """Raise ValueError unless `action` holds integer ids in [0, num_actions) of an
    accepted shape (host-side, on concrete values)."""
    a = np.asarray(action)
    error = action_type_error(a.shape, a.dtype, config, num_agents)
    if error:
        raise ValueError(error)
    if not np.all(np.asarray(action_in_range(a, config))):
        raise ValueError(
            f"action {a.tolist()!r} is not allowed; {config.action_type} ids are integers "
            f"in [0, {config.num_actions - 1}]"
        )


def apply_meta_action(
    vehicles: Vehicles,
    controlled: Array,
    action: Array,
    params: EnvParams,
    config: EnvConfig,
) -> Vehicles:
    """Update the targets of the controlled vehicles from their meta-actions.

    FASTER/SLOWER move one step on the target-speed grid from the index of the *current*
    speed; lane changes are relative to the current *target* lane and need the new lane
    to be reachable.

    Args:
        vehicles: the state.
        controlled: (num_agents,) slots of the controlled vehicles (static).
        action: (num_agents,) int action ids.
        params: env params.
        config: static config.

    Source: highway_env/vehicle/controller.py::MDPVehicle.act, ControlledVehicle.act
    """
    meta = meta_actions(action, config)
    v = speed_targets(vehicles, controlled, meta, params, config)
    target = v.target_lane_index[controlled]
    step = jnp.where(meta == LANE_RIGHT, 1, jnp.where(meta == LANE_LEFT, -1, 0))
    candidate = jnp.clip(target + step, 0, config.lanes_count - 1).astype(jnp.int32)
    s, r = local_coordinates(v.position[controlled], candidate)
    lane_change = (step != 0) & is_reachable_from(s, r)
    target = jnp.where(lane_change, candidate, target)
    return v.replace(target_lane_index=v.target_lane_index.at[controlled].set(target))


def meta_actions(action: Array, config: EnvConfig) -> Array:
    """(num_agents,) meta actions (LANE_LEFT..SLOWER) of action ids; invalid ids give IDLE."""
    table = jnp.asarray(meta_action_table(config), jnp.int32)
    valid = action_in_range(action, config)
    return jnp.where(valid, table[jnp.clip(action, 0, config.num_actions - 1)], IDLE)


def speed_targets(
    vehicles: Vehicles, controlled: Array, meta: Array, params, config: EnvConfig
) -> Vehicles:
    """Vehicles with the controlled ones' speed index and target speed moved one step on
    the grid for FASTER/SLOWER, from the index of the *current* speed.

    Source: highway_env/vehicle/controller.py::MDPVehicle.act
    """
    v = vehicles
    n_speeds = config.num_target_speeds
    speed = v.speed[controlled]
    index = speed_to_index(speed, params.target_speeds)
    new_index = jnp.where(meta == FASTER, index + 1, jnp.where(meta == SLOWER, index - 1, 0))
    new_index = jnp.clip(new_index, 0, n_speeds - 1).astype(jnp.int32)
    speed_change = (meta == FASTER) | (meta == SLOWER)
    speed_index = jnp.where(speed_change, new_index, v.speed_index[controlled])
    target_speed = jnp.where(
        speed_change, params.target_speeds[new_index], v.target_speed[controlled]
    )
    return v.replace(
        speed_index=v.speed_index.at[controlled].set(speed_index),
        target_speed=v.target_speed.at[controlled].set(target_speed),
    )
