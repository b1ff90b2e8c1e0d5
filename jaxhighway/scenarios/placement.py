"""Vehicles placed on a road network at reset, as highway-env's constructors place them.
Port of highway_env/vehicle/kinematics.py::Vehicle.__init__/make_on_lane,
vehicle/controller.py::ControlledVehicle/MDPVehicle.__init__ and vehicle/behavior.py::
IDMVehicle.__init__ (highway-env 1.12.1)."""

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxhighway.behaviors import (
    IDM,
    Behavior,
    class_id,
    draw_behaviors,
    host_behavior_row,
    stack_rows,
)
from jaxhighway.controller import speed_to_index
from jaxhighway.lanes import closest_lane, position_at
from jaxhighway.types import Vehicles
from jaxhighway.utils import float_dtype


def place_vehicles(
    env, params, spawn_lane: Array, s: Array, speed: Array, heading: Array,
    target_speed: Array, delta: Array, destination: Array | None = None,
    present: Array | None = None, behavior: Behavior | None = None,
) -> Vehicles:  # fmt: skip
    """The vehicles of an episode, the env's K controlled vehicles first.

    Each vehicle starts at (s, 0) on its spawn lane with its heading and speed; its lane
    is the closest one (`get_closest_lane_index`), also its target lane. Controlled
    vehicles (MDPVehicle) snap their target speed to the speed grid; IDM vehicles keep
    `target_speed`, their exponent `delta` and the timer highway-env derives from their
    position. With `destination`, each vehicle plans its route from its lane
    (`plan_route_to`, the env's `route_table`).

    Args:
        env: the `NetworkEnv` (K = `env.num_agents`, `bit_exact`).
        params: its `NetworkParams`.
        spawn_lane: (N,) int lane ids; s: (N,) [m]; speed: (N,) [m/s]; heading: (N,)
            [rad]; target_speed: (N,) [m/s] (IDM vehicles); delta: (N,) IDM exponents;
            destination: (N,) int indices into the route table's destinations;
            present: (N,) bool, False for the vehicles a spawn left out, or None where
            every slot is a vehicle. The present ones are moved first (in order) and the
            absent ones last (`Vehicles.present`, `with_absent_slots`).
        behavior: (N, ...) each slot's traffic model (`traffic_behaviors`,
            `TrafficRows`), None on an IDM-only road.
    """
    f = float_dtype()
    exact = env.bit_exact
    if present is not None:
        order = present_first(present)
        spawn_lane, s, speed, heading, target_speed, delta, present = (
            a[order] for a in (spawn_lane, s, speed, heading, target_speed, delta, present)
        )
        destination = None if destination is None else destination[order]
        behavior = None if behavior is None else jax.tree.map(lambda a: a[order], behavior)
    s = s.astype(f)
    position = position_at(params.lanes.take(spawn_lane), s, jnp.zeros_like(s), exact)
    heading = heading.astype(f)
    lane = closest_lane(params.lanes, position, heading, exact)
    n = speed.shape[0]
    is_controlled = jnp.arange(n) < env.num_agents
    mdp_index = speed_to_index(speed, params.target_speeds)
    target = jnp.where(is_controlled, params.target_speeds[mdp_index], target_speed)
    timer = jnp.mod((position[:, 0] + position[:, 1]) * jnp.pi, params.mobil.lane_change_delay)
    v = Vehicles(
        position=position,
        heading=heading,
        speed=speed.astype(f),
        lane_index=lane,
        target_lane_index=lane,
        target_speed=target.astype(f),
        speed_index=jnp.where(is_controlled, mdp_index, 0).astype(jnp.int32),
        timer=jnp.where(is_controlled, 0.0, timer).astype(f),
        delta=jnp.where(is_controlled, 0.0, delta).astype(f),
        crashed=jnp.zeros(n, bool),
        impact=jnp.zeros((n, 2), f),
        has_impact=jnp.zeros(n, bool),
        check_collisions=jnp.ones(n, bool),
        is_controlled=is_controlled,
        route=None if destination is None else env.route_table.plan(lane, destination),
        behavior=behavior,
    )
    return v if present is None else with_absent_slots(v, present)


def randomized_slots(env) -> np.ndarray:
    """(N,) bool, the slots whose traffic vehicle draws its linear parameters at reset:
    those highway-env's scenario calls `randomize_behavior` on (`randomize_behavior`
    None, the default; the scenario's `randomized_traffic`: a bool for all its traffic
    vehicles or one per traffic vehicle in `road.vehicles` order), every traffic vehicle
    (True) or none (False)."""
    n, k = env.env_config.num_vehicles, env.num_agents
    choice = env.config.get("randomize_behavior")
    own = env.scenario.randomized_traffic
    traffic = np.broadcast_to(np.asarray(own if choice is None else choice, bool), (n - k,))
    return np.concatenate([np.zeros(k, bool), traffic])


def traffic_behaviors(key: Array, env, params) -> Behavior | None:
    """Every slot's traffic model at a sampled reset (`draw_behaviors`, the controlled
    vehicles' rows IDM), or None on an IDM-only road. Draws from `fold_in(key, 1)`, so
    the scenario's own draws from `key` stay as they are."""
    if not env.env_config.mixed_traffic:
        return None
    n, k = env.env_config.num_vehicles, env.num_agents
    return draw_behaviors(jax.random.fold_in(key, 1), jnp.arange(n) >= k, params,
                          jnp.asarray(randomized_slots(env)))  # fmt: skip


class TrafficRows:
    """The traffic models of a seeded reset, replayed on the host in highway-env's draw
    order: `add(rng)` where the scenario creates a traffic vehicle (an absent slot
    included), with highway-env's generator where it calls `randomize_behavior` on it (a
    LinearVehicle draws 3 + 2 uniforms there, before the IDM exponent's draw) and None
    where it keeps the class constants; `stacked()` gives the (N, ...) `Behavior` in slot
    order, or None on an IDM-only road."""

    def __init__(self, env, params):
        self.mixed = env.env_config.mixed_traffic
        self.params = params
        self.kind = class_id(env.config["other_vehicles_type"])
        self.rows = [host_behavior_row(IDM, None, params) for _ in range(env.num_agents)]

    def add(self, rng: np.random.Generator | None = None) -> None:
        if self.mixed:
            self.rows.append(host_behavior_row(self.kind, rng, self.params))

    def stacked(self) -> Behavior | None:
        return stack_rows(self.rows) if self.mixed else None


def with_absent_slots(v: Vehicles, present: Array) -> Vehicles:
    """`v` with the slots where `present` is False made absent, in the one form both a
    spawn and `parity.from_highway_env` give them: a copy of the last present vehicle,
    at speed 0, neither crashed, colliding, controlled nor holding an impact.

    Args:
        v: (N, ...) vehicles; present: (N,) bool, True on a prefix of the slots.
    """
    last = jnp.maximum(jnp.sum(present) - 1, 0)
    source = jnp.where(present, jnp.arange(present.shape[0]), last)
    v = jax.tree.map(lambda a: a[source], v)
    return v.replace(
        speed=jnp.where(present, v.speed, 0.0).astype(v.speed.dtype),
        speed_index=jnp.where(present, v.speed_index, 0).astype(jnp.int32),
        crashed=v.crashed & present,
        impact=jnp.where(present[:, None], v.impact, 0.0).astype(v.impact.dtype),
        has_impact=v.has_impact & present,
        check_collisions=v.check_collisions & present,
        is_controlled=v.is_controlled & present,
        present=present,
    )


def place_in_turn(candidates: Any, fixed: Any, clash: Callable) -> tuple[Array, Array]:
    """highway-env's spawn with retries: vehicle i takes the first of its T candidate
    spots that clashes with no spot already taken (the `fixed` ones, then those of the
    vehicles before it), and is left out if all T clash.

    Args:
        candidates: pytree of (M, T, ...) arrays, vehicle i's T tries in draw order.
        fixed: pytree of (F, ...) arrays, the spots taken before (the agents').
        clash: clash(tries, taken) -> (T, P) bool, for pytrees of (T, ...) and (P, ...).

    Returns:
        (try index (M,) int32 (0 where left out), placed (M,) bool).

    Source: highway_env/envs/merge_env.py::MergeGenericEnv._make_vehicles,
    envs/roundabout_env.py::RoundaboutGenericEnv._make_vehicles
    """
    m = jax.tree.leaves(candidates)[0].shape[0]
    taken = jax.tree.map(lambda a: a[:, 0], candidates)  # (M, ...), valid where placed

    def place(carry, i):
        taken, placed = carry
        tries = jax.tree.map(lambda a: a[i], candidates)
        blocked = jnp.any(clash(tries, fixed), axis=1)
        blocked = blocked | jnp.any(clash(tries, taken) & placed[None, :], axis=1)
        first = jnp.argmax(~blocked).astype(jnp.int32)
        ok = ~blocked[first]
        spot = jax.tree.map(lambda a: a[first], tries)
        taken = jax.tree.map(lambda t, x: t.at[i].set(x), taken, spot)
        return (taken, placed.at[i].set(ok)), (jnp.where(ok, first, 0), ok)

    init = (taken, jnp.zeros(m, bool))
    _, (first, placed) = jax.lax.scan(place, init, jnp.arange(m))
    return first, placed


def present_first(present: Array) -> Array:
    """The slot order that keeps the present vehicles first, in order, and moves the
    absent ones last (stable): (N,) int32 indices into the (N,) slots."""
    return jnp.argsort(~present, stable=True).astype(jnp.int32)


def class_traffic_rows(env, params) -> Behavior | None:
    """`TrafficRows.stacked()` of a scenario that calls `randomize_behavior` on none of its
    traffic: every traffic slot its class's constants (no draw)."""
    rows = TrafficRows(env, params)
    for _ in range(env.env_config.num_vehicles - env.num_agents):
        rows.add()
    return rows.stacked()
