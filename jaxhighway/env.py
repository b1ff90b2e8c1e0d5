"""The highway environment: reset, frame loop, observation, reward, termination, auto-reset.
Port of highway_env/envs/common/abstract.py::AbstractEnv.step/_simulate and
highway_env/envs/highway_env.py::HighwayEnv (highway-env 1.12.1)."""

import functools
import json
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax._src import core as jax_core

from jaxhighway.actions import action_ids, apply_meta_action, check_action
from jaxhighway.bicycle import step_bicycles
from jaxhighway.collisions import handle_collisions, handle_listed_collisions, listed_pairs
from jaxhighway.continuous_actions import (
    as_kinematic_controlled,
    check_continuous_action,
    commanded,
    commands,
    speed_limits,
    vehicle_speed_limits,
)
from jaxhighway.continuous_actions import steering_tangent as command_tangent
from jaxhighway.controller import speed_control, steering_tangent
from jaxhighway.kinematics import heading_direction, step_kinematics
from jaxhighway.lidar import observe_lidar
from jaxhighway.linear_vehicle import linear_steering_tangent
from jaxhighway.mobil import idm_act
from jaxhighway.neighbours import initial_order, neighbour_index, resort
from jaxhighway.observations import observe_kinematics
from jaxhighway.occupancy_grid import observe_occupancy_grid
from jaxhighway.params import EnvConfig, EnvParams
from jaxhighway.rewards import combine_rewards, reward_components
from jaxhighway.road import closest_lane_index, local_coordinates
from jaxhighway.scenarios.highway import spawn_vehicles
from jaxhighway.time_to_collision import observe_ttc
from jaxhighway.types import EnvState, Vehicles
from jaxhighway.utils import compiler_options, float_dtype

# Bound on the static list of pairs with a controlled vehicle (highway-fast-v0 lists 20);
# longer lists use the sorted broad phase.
MAX_LISTED_PAIRS = 64


@functools.cache
def _shared_jits(options: tuple) -> tuple:
    """(top-level reset, top-level step, traced reset, traced step), each jitted with the
    env as its static first argument. Top-level calls compile with the CPU options (a
    checked env has checked the action on the host: no device checks); XLA accepts
    compiler options only on a top-level jit, so calls from inside a trace use plain
    jits."""

    def reset(env, key, params):
        return env.reset_env(key, params)

    def top_step(env, key, state, action, params):
        return env._step_auto_reset(key, state, action, params, device_checks=False)

    def traced_step(env, key, state, action, params):
        return env.step_auto_reset(key, state, action, params)

    top = {"static_argnums": 0, "compiler_options": dict(options)}
    return (jax.jit(reset, **top), jax.jit(top_step, **top),
            jax.jit(reset, static_argnums=0), jax.jit(traced_step, static_argnums=0))  # fmt: skip


class Env:
    """What every jaxhighway env shares: gymnax's contract (`reset`/`step` jitted at top
    level with `jaxhighway.compiler_options()`, traced into the caller's transformations
    otherwise), auto-reset, the checked-action mode, and the spaces.

    Subclasses set `env_config` fields and implement `reset_env(key, params)`,
    `observe(state)` and `_step_env(key, state, action, params, device_checks)`.
    """

    def __init__(
        self,
        config: EnvConfig,
        resolved: dict[str, Any],
        checked: bool = False,
        bit_exact: bool = False,
    ):
        self.env_config = config
        self.config = resolved
        # Every config key, static ones read at trace time included (equal envs trace alike).
        self._config_text = json.dumps(resolved, sort_keys=True, default=repr)
        self.checked = checked
        self.bit_exact = bit_exact
        self.controlled = np.asarray(config.controlled_index, np.int32)
        # The jitted reset/step take the env as a static argument, so that equal envs (a
        # second `make` of the same config) share one compiled program.
        top_reset, top_step, traced_reset, traced_step = _shared_jits(
            tuple(sorted(compiler_options().items()))
        )
        self._reset = functools.partial(top_reset, self)
        self._step = functools.partial(top_step, self)
        self._traced_reset = functools.partial(traced_reset, self)
        self._traced_step = functools.partial(traced_step, self)

    def _key(self):
        return (type(self), self.env_config, self._config_text, self.checked, self.bit_exact)

    def __hash__(self) -> int:
        # Equal configs share jit caches (`self` is a static argument).
        return hash(self._key())

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Env) and self._key() == other._key()

    # ------------------------------------------------------------------ spaces
    @property
    def num_agents(self) -> int:
        return self.env_config.controlled_vehicles

    @property
    def multi_agent(self) -> bool:
        return self.env_config.multi_agent_observation

    @property
    def num_actions(self) -> int:
        return self.env_config.num_actions

    @property
    def observation_shape(self) -> tuple[int, ...]:
        single = self.env_config.single_observation_shape
        return (self.num_agents, *single) if self.multi_agent else single

    @property
    def action_shape(self) -> tuple[int, ...]:
        c = self.env_config
        agents = (self.num_agents,) if c.multi_agent_action else ()
        if c.action_type == "ContinuousAction":
            return (*agents, c.action_size)
        return agents

    def _checked_action(self, action) -> np.ndarray:
        """`action` as one dtype and shape per env (host-side, concrete values), so that
        ints, NumPy ints, integral floats and bools compile one step; ValueError if bad."""
        if self.env_config.action_type == "ContinuousAction":
            check_continuous_action(action, self.env_config, self.num_agents)
            return np.asarray(action, float_dtype())
        check_action(action, self.env_config, self.num_agents)
        ids = np.asarray(action).astype(np.int32)
        return ids.reshape(()) if self.num_agents == 1 else ids

    def _continuous_action(self, action: Array, device_checks: bool) -> Array:
        """ContinuousAction's action as an array (shape checked statically); with
        `device_checks`, a host callback raises on a non-finite entry."""
        action = jnp.asarray(action)
        # The shape and dtype are static: checked on zeros of them, also under a trace.
        check_continuous_action(np.zeros(action.shape, action.dtype), self.env_config,
                                self.num_agents)  # fmt: skip
        if device_checks:
            bad = functools.partial(_raise_if_bad_continuous, self.env_config, self.num_agents)
            jax.debug.callback(bad, jnp.any(~jnp.isfinite(action)), action)
        return action

    def _action_ids(self, action: Array, device_checks: bool) -> Array:
        """(num_agents,) action ids (-1 where invalid); with `device_checks`, a host
        callback raises on a bad action."""
        ids = action_ids(action, self.env_config, self.num_agents)
        if device_checks:
            bad_action = functools.partial(_raise_if_bad_action, self.env_config, self.num_agents)
            jax.debug.callback(bad_action, jnp.any(ids < 0), action)
        return ids

    def _command(self, action, dtype, device_checks: bool):
        """The kinematic Vehicles' command of one env step (ContinuousAction,
        DiscreteAction): (acceleration [m/s2], tan steering, min speed, max speed [m/s],
        steering [rad]), (num_agents,) each, held over the step's frames
        (`continuous_actions`; the angle itself for BicycleVehicles)."""
        c = self.env_config
        if c.action_type == "DiscreteAction":
            action = self._action_ids(action, device_checks)
        else:
            action = self._continuous_action(action, device_checks)
        acc, steering = commands(action, c, self.num_agents, dtype, self.bit_exact)
        low, high = speed_limits(c, self.num_agents, dtype)
        return acc, command_tangent(steering, self.bit_exact), low, high, steering

    def episode_step_bound(self, params) -> int:
        """Env steps after which an episode has surely ended (host int, for fixed-length
        evaluation rollouts): the time limit's steps, or the scenario's cap where
        highway-env has no time limit (merge-v0: 200, as EnvPool's)."""
        duration = float(np.max(np.asarray(params.duration)))
        if np.isfinite(duration):
            return int(np.ceil(duration * self.env_config.policy_frequency))
        return int(params.episode_step_cap)

    def step_env(
        self, key: Array, state: EnvState, action: Array, params: EnvParams
    ) -> tuple[Array, EnvState, Array, Array, Array, dict[str, Any]]:
        """One env step (policy period) without auto-reset. `key` is unused (dynamics are
        deterministic) and kept for API symmetry. A checked env raises from a host
        callback on a bad action."""
        return self._step_env(key, state, action, params, self.checked)

    # ------------------------------------------------------------------ jitted API
    def reset(self, key: Array, params: EnvParams) -> tuple[Array, EnvState]:
        """Sample a new episode (jitted; also callable inside the caller's transformations)."""
        if _top_level():
            return self._reset(key, params)
        return self._traced_reset(key, params)

    def step(
        self, key: Array, state: EnvState, action: Array, params: EnvParams
    ) -> tuple[Array, EnvState, Array, Array, Array, dict[str, Any]]:
        """One env step with auto-reset; `info["final_observation"]` is the pre-reset obs.

        Jitted, and callable inside the caller's `jit`/`vmap`/`scan`/`shard_map`. With
        `checked=True`, a bad action raises: a `ValueError` at top level, an error raised
        from a host callback (a `JaxRuntimeError` carrying the same message) inside a
        trace.
        """
        if not _top_level():
            return self._traced_step(key, state, action, params)
        if self.checked:
            action = self._checked_action(action)
        return self._step(key, state, action, params)

    def step_auto_reset(
        self, key: Array, state: EnvState, action: Array, params: EnvParams
    ) -> tuple[Array, EnvState, Array, Array, Array, dict[str, Any]]:
        """`step` without its jit (the function `step` compiles)."""
        return self._step_auto_reset(key, state, action, params, self.checked)

    def _step_auto_reset(self, key, state, action, params, device_checks: bool):
        key_step, key_reset = jax.random.split(key)
        obs_st, state_st, reward, terminated, truncated, info = self._step_env(
            key_step, state, action, params, device_checks
        )
        obs_re, state_re = self.reset_env(key_reset, params)
        done = info["done"]
        state = jax.tree.map(lambda r, s: jnp.where(done, r, s), state_re, state_st)
        obs = jnp.where(done, obs_re, obs_st)
        info["final_observation"] = obs_st
        return obs, state, reward, terminated, truncated, info


class HighwayEnv(Env):
    """highway-v0 / highway-fast-v0 with K controlled MDP vehicles among IDM/MOBIL traffic.

    - Observation: Kinematics, float32 (obs_vehicles, num_features), TimeToCollision
      (3, 3, T), OccupancyGrid (num_features, nx, ny) (uint8 `as_image`) or
      LidarObservation (cells, 2), with an
      agent axis first with MultiAgentObservation.
    - Action: DiscreteMetaAction ids, int () or (num_agents,) with MultiAgentAction
      (0 LANE_LEFT, 1 IDLE, 2 LANE_RIGHT, 3 FASTER, 4 SLOWER). Without MultiAgentAction
      the action drives the first controlled vehicle only and the others keep their
      targets, as in highway-env. Ids that are not an integer in range act as IDLE; with
      `checked=True`, `step` raises instead.
    - Reward: highway-env's reward, per controlled vehicle (agent 0 is highway-env's).
    - terminated: per agent, crashed (sticky) or off-road with `offroad_terminal`.
    - truncated: per agent, time >= duration, or the episode ended (see
      `multi_agent_termination`) while this agent was not terminated.
    - The episode ends when agent 0 terminates (highway-env), or any/all agents with
      `multi_agent_termination`, or at the time limit; `step` then auto-resets and puts
      the last observation in `info["final_observation"]`.
    - With `bit_exact=True` (see `jaxhighway.make`), float64 runs round every operation
      as highway-env's NumPy code does.

    `reset` and `step` follow gymnax's contract: call them at top level (they are jitted
    with `jaxhighway.compiler_options()`) or inside your own `jit`/`vmap`/`lax.scan`/
    `shard_map` (they are then traced into your computation), with the same results.

    Example:
        >>> env, params = jaxhighway.make("highway-v0")
        >>> obs, state = env.reset(jax.random.key(0), params)
        >>> obs, state, reward, terminated, truncated, info = env.step(
        ...     jax.random.key(1), state, 1, params)
    """

    def __init__(
        self,
        config: EnvConfig,
        resolved: dict[str, Any],
        checked: bool = False,
        bit_exact: bool = False,
    ):
        # Bounds of the collision broad phase's fast path (beyond them an exhaustive
        # path runs, see `collisions.handle_collisions`).
        self.collision_window = 8
        self.max_collision_pairs = 16
        # Where only the controlled vehicles check collisions (highway-fast-v0), the few
        # pairs that involve them are listed statically instead (no bound, no sort).
        pairs = listed_pairs(config.num_vehicles, config.controlled_index)
        few = len(pairs[0]) <= MAX_LISTED_PAIRS
        self.listed_collision_pairs = pairs if not config.traffic_check_collisions and few else None
        super().__init__(config, resolved, checked, bit_exact)

    def _key(self):
        return (
            *super()._key(),
            self.collision_window,
            self.max_collision_pairs,
            self.listed_collision_pairs is not None,
        )

    # ------------------------------------------------------------------ pure API
    def reset_env(self, key: Array, params: EnvParams) -> tuple[Array, EnvState]:
        """Sample a new episode (no auto-reset logic)."""
        vehicles = as_kinematic_controlled(spawn_vehicles(key, params, self.env_config),
                                           self.env_config)  # fmt: skip
        state = EnvState(
            vehicles=vehicles,
            time=jnp.zeros((), float_dtype()),
            steps=jnp.zeros((), jnp.int32),
        )
        return self.observe(state, params), state

    def observe(self, state: EnvState, params: EnvParams | None = None) -> Array:
        """The observation of every agent, or of the first controlled vehicle only (no
        agent axis) in single-agent mode, as highway-env (`params`: the speed grid of
        TimeToCollision; Kinematics does not read it)."""
        c = self.env_config
        observers = jnp.asarray(self.controlled if self.multi_agent else self.controlled[:1])
        if c.obs_type == "TimeToCollision":
            if params is None:
                raise ValueError("the TimeToCollision observation needs params (target_speeds)")

            def one(observer):
                return observe_ttc(state.vehicles, observer, params.target_speeds,
                                   c.lanes_count, c.ttc_bins, c.policy_frequency,
                                   self.bit_exact)  # fmt: skip

            obs = jax.vmap(one)(observers)
        elif c.obs_type == "OccupancyGrid":
            obs = jax.vmap(observe_occupancy_grid, in_axes=(None, 0, None, None, None))(
                state.vehicles, observers, c.occupancy_grid, c.lanes_count, self.bit_exact
            )
        elif c.obs_type == "LidarObservation":
            obs = jax.vmap(observe_lidar, in_axes=(None, 0, None, None, None, None))(
                state.vehicles, observers, c.lidar_cells, c.lidar_range, c.lidar_normalize,
                self.bit_exact,
            )  # fmt: skip
        else:
            obs = jax.vmap(observe_kinematics, in_axes=(None, 0, None, None))(
                state.vehicles, observers, c, self.bit_exact
            )
        return obs if self.multi_agent else obs[0]

    def _simulate(
        self, vehicles: Vehicles, params: EnvParams, command=None
    ) -> tuple[Vehicles, Array]:
        """One env step's frames. Returns (vehicles, whether the collision test's
        exhaustive path was needed). `command`: the controlled kinematic vehicles'
        (acceleration, steering tangent, min speed, max speed), (num_agents,) each, or
        None for MDP vehicles.

        The frames run with the collision test's fast path; if its bounds were exceeded
        in some frame (a dense pile-up), the step is redone from the same start with the
        exhaustive path in every frame, in a while loop that runs at most once. Its input
        is made loop-variant so that XLA cannot hoist the redo out of the loop.
        """
        fast, needed = self._frames(vehicles, params, False, command)
        if self.listed_collision_pairs is not None:  # no bound to exceed
            return fast, needed

        def redo(carry):
            _, _, zero = carry
            # x - 0 keeps every value and the sign of zeros; XLA cannot fold it (zero is a
            # loop carry, not a constant).
            start = vehicles.replace(position=vehicles.position - zero)
            redone = self._frames(start, params, True, command)[0]
            return redone, jnp.zeros((), bool), zero * 0.5

        zero = jnp.zeros((), vehicles.position.dtype)
        vehicles, _, _ = jax.lax.while_loop(lambda c: c[1], redo, (fast, needed, zero))
        return vehicles, needed

    def _frames(self, vehicles: Vehicles, params: EnvParams, exhaustive: bool, command=None):
        c = self.env_config
        dt = c.dt
        exact = self.bit_exact
        controlled = self.controlled
        limits = vehicle_speed_limits(command, controlled, c.num_vehicles, c,
                                      vehicles.speed.dtype)  # fmt: skip

        def frame(carry, _):
            # `direction` (cos, sin of the headings) is computed once per frame and
            # shared: XLA:CPU's sin and cos are slow and fusion would duplicate them.
            v, order, direction, command_acc = carry
            index = neighbour_index(v.position, order, c.lanes_count)
            # 2. road.act(): controlled vehicles follow their targets, traffic runs IDM/MOBIL.
            v, idm_acc = idm_act(v, index, params, c.lanes_count, exact, direction)
            tan_steering = steering_tangent(
                v.position, v.heading, v.speed, v.target_lane_index, exact
            )
            if v.behavior is not None:
                tan_steering = with_linear_steering(v, tan_steering, exact)
            acc = jnp.where(v.is_controlled, speed_control(v.speed, v.target_speed), idm_acc)
            if command is not None:  # kinematic Vehicles: the stored, clipped command
                acc, tan_steering, command_acc = commanded(v, controlled, command, command_acc,
                                                           acc, tan_steering)  # fmt: skip
            # 3. road.step(dt): IDM timers, kinematics, then collisions.
            v = v.replace(timer=jnp.where(v.is_controlled, v.timer, v.timer + dt))
            # BicycleVehicles step after the kinematic step: the lanes once, after both.
            lanes_here = False if c.dynamical else None
            stepped = step_kinematics(v, tan_steering, acc, dt, c.lanes_count, direction, exact,
                                      closest_lane=lanes_here, speed_limits=limits)  # fmt: skip
            if c.dynamical:
                stepped = step_bicycles(v, stepped, controlled, command[4], command_acc, dt,
                                        exact)  # fmt: skip
                stepped = stepped.replace(lane_index=closest_lane_index(
                    stepped.position, stepped.heading, c.lanes_count, exact))  # fmt: skip
            v = stepped
            direction = heading_direction(v.heading, exact)
            order = resort(v.position[:, 0], order)
            if self.listed_collision_pairs is not None:
                v = handle_listed_collisions(v, self.listed_collision_pairs, dt, exact, direction)
                return (v, order, direction, command_acc), jnp.zeros((), bool)
            v, exceeded = handle_collisions(
                v, order, dt, self.collision_window, self.max_collision_pairs, exact,
                direction, exhaustive,
            )  # fmt: skip
            return (v, order, direction, command_acc), exceeded

        direction = heading_direction(vehicles.heading, exact)
        command_acc = None if command is None else command[0]
        carry = (vehicles, initial_order(vehicles.position[:, 0]), direction, command_acc)
        (vehicles, *_), exceeded = jax.lax.scan(frame, carry, None, length=c.n_frames)
        return vehicles, jnp.any(exceeded)

    def _step_env(self, key, state, action, params, device_checks: bool):
        del key
        c = self.env_config
        # 1. Time advances before simulating; the action sets targets (MDP vehicles) or
        # the command (kinematic Vehicles) on frame 0.
        time = state.time + 1 / c.policy_frequency
        vehicles, command = state.vehicles, None
        if c.action_type == "DiscreteMetaAction":
            ids = self._action_ids(action, device_checks)
            vehicles = apply_meta_action(vehicles, self.controlled, ids, params, c)
        else:
            command = self._command(action, vehicles.speed.dtype, device_checks)
        vehicles, exhaustive = self._simulate(vehicles, params, command)
        state = EnvState(vehicles=vehicles, time=time, steps=state.steps + c.n_frames)
        obs = self.observe(state, params)
        components = reward_components(vehicles, self.controlled, params, c.lanes_count)
        reward = combine_rewards(components, params)
        on_road = components["on_road_reward"] > 0
        crashed = vehicles.crashed[self.controlled]
        terminated = crashed | (params.offroad_terminal & ~on_road)
        time_up = time >= params.duration
        episode_terminated, truncated = episode_end(terminated, time_up, c)
        info = {
            "speed": vehicles.speed[self.controlled],
            "crashed": crashed,
            "on_road": on_road,
            "rewards": components,
            "episode_terminated": episode_terminated,
            "done": episode_terminated | time_up,
            # Some frame needed the collision test's exhaustive path (no pair is missed).
            "collision_exhaustive": exhaustive,
        }
        if not self.multi_agent:
            reward, terminated, truncated = reward[0], terminated[0], truncated[0]
            info = jax.tree.map(lambda x: x[0] if x.ndim else x, info)
        return obs, state, reward, terminated, truncated, info


def with_linear_steering(v: Vehicles, tan_steering: Array, exact: bool) -> Array:
    """`tan_steering` (num_vehicles,) with LinearVehicle's controller for the linear
    traffic (on straight lanes the pursuit point's heading is 0)."""
    _, lateral = local_coordinates(v.position, v.target_lane_index)
    linear = linear_steering_tangent(v.behavior.steering, lateral, 0.0, v.heading, v.speed, exact)
    return jnp.where(v.behavior.linear & ~v.is_controlled, linear, tan_steering)


def episode_end(terminated: Array, time_up: Array, config: EnvConfig) -> tuple[Array, Array]:
    """(whether the episode terminated, per-agent truncated) from per-agent `terminated`
    (num_agents,) and the time limit: the episode ends as `multi_agent_termination`
    says (agent 0 as highway-env, any or all agents), and an agent that has not
    terminated when it ends is truncated."""
    episode_terminated = {
        "agent_0": terminated[0],
        "any": jnp.any(terminated),
        "all": jnp.all(terminated),
    }[config.multi_agent_termination]
    return episode_terminated, time_up | (episode_terminated & ~terminated)


def _top_level() -> bool:
    """Whether no JAX transformation is tracing the caller (its arguments are concrete)."""
    return jax_core.trace_state_clean()


def _raise_if_bad_action(config: EnvConfig, num_agents: int, bad, action) -> None:
    if np.any(bad):
        check_action(action, config, num_agents)


def _raise_if_bad_continuous(config: EnvConfig, num_agents: int, bad, action) -> None:
    if np.any(bad):
        check_continuous_action(action, config, num_agents)
