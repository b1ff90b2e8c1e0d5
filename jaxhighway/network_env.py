"""The generic road-network environment: reset, frame loop, observation, termination and
auto-reset for any scenario of `jaxhighway.scenarios` built on a lane table (the dense
path: every pair of the few tens of vehicles). Port of highway_env/envs/common/abstract.py::
AbstractEnv.step/_simulate and road/road.py::Road.act/step (highway-env 1.12.1).
"""

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct
from jax import Array

from jaxhighway import network_observation
from jaxhighway.bicycle import step_bicycles
from jaxhighway.continuous_actions import (
    as_kinematic_controlled,
    commanded,
    lane_change_ids,
    vehicle_speed_limits,
)
from jaxhighway.env import Env, episode_end
from jaxhighway.kinematics import heading_direction, step_kinematics
from jaxhighway.lanes import (
    LaneTable,
    closest_lane_from,
    local_coordinates,
    on_every_lane,
    on_lane,
)
from jaxhighway.network import RoadSpec
from jaxhighway.network_collisions import handle_all_pairs, handle_obstacle_collisions
from jaxhighway.network_neighbours import Obstacles
from jaxhighway.network_traffic import act, apply_meta_action
from jaxhighway.params import (
    EnvConfig,
    IDMParams,
    MOBILParams,
    _checked_replace,
    steps_until,
    time_after,
)
from jaxhighway.road_following import topology
from jaxhighway.routes import RouteTable
from jaxhighway.time_to_collision import (
    connected_road_layers,
    roads_leaving_end,
)
from jaxhighway.types import EnvState, Vehicles
from jaxhighway.utils import float_dtype


@struct.dataclass
class NetworkParams:
    """Dynamic parameters of a road-network scenario: change or vmap them without
    retracing (`replace` casts and checks values as `EnvParams.replace` does).

    Attributes:
        lanes: the road's lane table (geometry, speed limits, forbidden lanes).
        obstacles: static obstacles.
        reward_weights: {reward term: weight}, highway-env's config values.
        reward_speed_range: (2,) speeds mapped to [0, 1] [m/s].
        normalize_reward: map the reward to [0, 1] (where the scenario does).
        target_speeds: (num_target_speeds,) MDPVehicle speed grid [m/s].
        duration: time limit [s] (inf: none, as highway-env's merge-v0).
        idm, mobil: traffic behaviour constants.
        spawn: the scenario's spawn parameters {name: array}.
        behavior: the traffic models' class mixture and constants
            (`jaxhighway.behaviors.BehaviorParams`), None for IDM-only traffic.
        policy_frequency: [Hz], static.
        episode_step_cap: static bound on an episode's steps where there is no time
            limit (for fixed-length rollouts and gymnax's `max_steps_in_episode`).
        truncate_at_step_cap: static, whether episodes are truncated after
            `episode_step_cap` steps (an id registered with gymnasium's TimeLimit and no
            time limit of its own: two-way-v0).
    """

    lanes: LaneTable
    obstacles: Obstacles
    reward_weights: dict[str, Array]
    reward_speed_range: Array
    normalize_reward: Array
    target_speeds: Array
    duration: Array
    idm: IDMParams
    mobil: MOBILParams
    spawn: dict[str, Array]
    behavior: Any = None
    policy_frequency: float = struct.field(pytree_node=False, default=1)
    episode_step_cap: int = struct.field(pytree_node=False, default=200)
    truncate_at_step_cap: bool = struct.field(pytree_node=False, default=False)

    @property
    def max_steps_in_episode(self) -> Array:
        """Env steps until the time limit (int32, gymnax's name; see `EnvParams`), or
        `episode_step_cap` where there is none (duration inf)."""
        finite = jnp.isfinite(self.duration)
        steps = steps_until(jnp.where(finite, self.duration, 0), self.policy_frequency)
        return jnp.where(finite, steps, self.episode_step_cap)

    def time_after(self, steps: Array) -> Array:
        """Time [s] after `steps` env steps, accumulated as the env accumulates it."""
        return time_after(steps, self.duration.dtype, self.policy_frequency)


NetworkParams.replace = _checked_replace


def is_on_road(lanes: LaneTable, position: Array, lane: Array, exact: bool = False) -> Array:
    """Whether vehicles are on their current (closest) lane (bool).

    Source: highway_env/vehicle/objects.py::RoadObject.on_road
    """
    rows = lanes.take(lane)
    s, r = local_coordinates(rows, position, exact)
    return on_lane(rows, s, r)


class NetworkEnv(Env):
    """A scenario of `jaxhighway.scenarios` on a road network: K controlled MDP vehicles
    among IDM/MOBIL traffic and static obstacles.

    Observation, action, auto-reset, `checked` and `bit_exact` as `HighwayEnv`; reward,
    termination and spawn from the scenario (see its module), and the routes its vehicles
    plan at reset (`route_table`, None where they drive without one);
    `traffic_lane_changes=False` keeps the IDM vehicles on their lanes (highway-env's
    `enable_lane_change = False`). Per-agent reward and
    termination are the scenario's formulas about each controlled vehicle.
    """

    def __init__(
        self,
        scenario,
        config: EnvConfig,
        resolved: dict[str, Any],
        spec: RoadSpec,
        checked: bool = False,
        bit_exact: bool = False,
        route_table: RouteTable | None = None,
        traffic_lane_changes: bool = True,
    ):
        self.scenario = scenario
        self.route_table = route_table
        self.traffic_lane_changes = traffic_lane_changes
        self.spec = spec
        # Whether a spawn may leave traffic slots empty (`Vehicles.present`).
        self.partial_spawn = bool(getattr(scenario, "partial_spawn", False))
        # TimeToCollision's road search (host constants; see `connected_along_route`).
        self.road_layers = connected_road_layers(spec)
        self.roads_leaving_end = roads_leaving_end(spec)
        self.connected_lanes = bool(resolved["neighbour_vehicles_connected_lanes"])
        self.topology = topology(spec, self.connected_lanes, float_dtype())
        super().__init__(config, resolved, checked, bit_exact)

    def _key(self):
        return (*super()._key(), self.scenario.name, self.spec, self.connected_lanes,
                self.traffic_lane_changes)  # fmt: skip

    # ------------------------------------------------------------------ pure API
    def reset_env(self, key: Array, params: NetworkParams) -> tuple[Array, EnvState]:
        """Sample a new episode (no auto-reset logic)."""
        vehicles = as_kinematic_controlled(self.scenario.spawn(key, params, self),
                                           self.env_config)  # fmt: skip
        state = EnvState(
            vehicles=vehicles, time=jnp.zeros((), float_dtype()), steps=jnp.zeros((), jnp.int32)
        )
        return self.observe(state, params), state

    def observe(self, state: EnvState, params: NetworkParams) -> Array:
        """The observation of every agent (or of the first controlled vehicle only,
        without an agent axis, in single-agent mode): `jaxhighway.network_observation`."""
        return network_observation.observe(self, state, params)

    def _frames(self, vehicles: Vehicles, params: NetworkParams, command=None) -> Vehicles:
        """`n_frames` frames of road.act() and road.step(dt); `command`: the kinematic
        controlled vehicles' (see `Env._command`), None for MDP vehicles."""
        c, exact = self.env_config, self.bit_exact
        dt = c.dt
        lanes, topo, obstacles = params.lanes, self.topology, params.obstacles
        controlled = self.controlled
        f = vehicles.speed.dtype
        limits = vehicle_speed_limits(command, controlled, vehicles.speed.shape[0], c, f)
        # Every lane's coordinates of the obstacles (fixed) and of the vehicles (from each
        # frame's lane update, reused by the next frame's decisions).
        obstacle_s, obstacle_r = on_every_lane(lanes, obstacles.position.astype(f), exact)

        def frame(carry, _):
            v, direction, s, r, command_acc = carry
            coordinates = (jnp.concatenate([s, obstacle_s]), jnp.concatenate([r, obstacle_r]))
            # road.act(): every vehicle decides (controlled MDP vehicles follow their
            # targets, kinematic ones their command).
            v, tan_steering, acc = act(v, obstacles, params, lanes, topo, direction, exact,
                                       coordinates, self.traffic_lane_changes,
                                       command is None)  # fmt: skip
            if command is not None:
                acc, tan_steering, command_acc = commanded(v, controlled, command, command_acc,
                                                           acc, tan_steering)  # fmt: skip
            # road.step(dt): IDM timers, kinematics and lanes, then collisions.
            v = v.replace(timer=jnp.where(v.is_controlled, v.timer, v.timer + dt))
            stepped = step_kinematics(v, tan_steering, acc, dt, 0, direction, exact,
                                      closest_lane=False, speed_limits=limits)  # fmt: skip
            if c.dynamical:
                stepped = step_bicycles(v, stepped, controlled, command[4], command_acc, dt,
                                        exact)  # fmt: skip
            v = stepped
            s, r = on_every_lane(lanes, v.position, exact)
            v = v.replace(lane_index=closest_lane_from(lanes, s, r, v.heading, exact))
            direction = heading_direction(v.heading, exact)
            v = handle_all_pairs(v, dt, exact, direction)
            v = handle_obstacle_collisions(v, obstacles, dt, direction, exact)
            return (v, direction, s, r, command_acc), None

        s, r = on_every_lane(lanes, vehicles.position, exact)
        command_acc = None if command is None else command[0]
        carry = (vehicles, heading_direction(vehicles.heading, exact), s, r, command_acc)
        (vehicles, *_), _ = jax.lax.scan(frame, carry, None, length=c.n_frames)
        return vehicles

    def _step_env(self, key, state, action, params, device_checks: bool):
        del key
        c = self.env_config
        time = state.time + 1 / c.policy_frequency
        vehicles, command = state.vehicles, None
        if c.action_type == "DiscreteMetaAction":
            ids = self._action_ids(action, device_checks)
            vehicles = apply_meta_action(
                vehicles, self.controlled, ids, params, c, params.lanes, self.topology,
                self.bit_exact,
            )  # fmt: skip
        else:
            ids = lane_change_ids(action, c, self.num_agents)
            command = self._command(action, vehicles.speed.dtype, device_checks)
        vehicles = self._frames(vehicles, params, command)
        state = EnvState(vehicles=vehicles, time=time, steps=state.steps + c.n_frames)
        obs = self.observe(state, params)
        components = self.scenario.rewards(self, vehicles, ids, params)
        reward = self.scenario.reward(components, params)
        terminated = self.scenario.terminated(self, vehicles, params)
        time_up = time >= params.duration
        if params.truncate_at_step_cap:
            time_up = time_up | (state.steps >= params.episode_step_cap * c.n_frames)
        episode_terminated, truncated = episode_end(terminated, time_up, c)
        controlled = self.controlled
        info = {
            "speed": vehicles.speed[controlled],
            "crashed": vehicles.crashed[controlled],
            "on_road": is_on_road(
                params.lanes,
                vehicles.position[controlled],
                vehicles.lane_index[controlled],
                self.bit_exact,
            ),  # fmt: skip
            "rewards": components,
            "episode_terminated": episode_terminated,
            "done": episode_terminated | time_up,
            "collision_exhaustive": jnp.zeros((), bool),
        }
        if hasattr(self.scenario, "info"):
            info.update(self.scenario.info(self, vehicles, params))
        if not self.multi_agent:
            reward, terminated, truncated = reward[0], terminated[0], truncated[0]
            info = jax.tree.map(lambda x: x[0] if x.ndim else x, info)
        return obs, state, reward, terminated, truncated, info
