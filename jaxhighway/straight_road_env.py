"""The straight road's env (highway-v0, highway-fast-v0): reset, frame loop with the x-sorted
neighbour index and collision broad phase, observation, reward and termination. Port of
highway_env/envs/common/abstract.py::AbstractEnv._simulate and
highway_env/envs/highway_env.py::HighwayEnv (highway-env 1.12.1)."""

from typing import Any

import jax
import jax.numpy as jnp
from jax import Array

from jaxhighway.actions import apply_meta_action
from jaxhighway.bicycle import step_bicycles
from jaxhighway.collisions import handle_collisions, handle_listed_collisions, listed_pairs
from jaxhighway.continuous_actions import (
    as_kinematic_controlled,
    commanded,
    vehicle_speed_limits,
)
from jaxhighway.controller import speed_control, steering_tangent
from jaxhighway.env import Env, episode_end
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
from jaxhighway.utils import float_dtype

# Bound on the static list of pairs with a controlled vehicle (highway-fast-v0 lists 20);
# longer lists use the sorted broad phase.
MAX_LISTED_PAIRS = 64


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
