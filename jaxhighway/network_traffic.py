"""Traffic on road networks, dense path: IDM/MOBIL decisions and the controlled vehicles'
lane targets, for the few tens of vehicles of a scenario, from what each vehicle sees
(`jaxhighway.network_neighbours`; lane continuation is `jaxhighway.road_following`). Port
of highway_env/vehicle/controller.py::ControlledVehicle.act and vehicle/behavior.py::
IDMVehicle.act/change_lane_policy/mobil/acceleration (highway-env 1.12.1).

Objects are indexed as in `jaxhighway.network_neighbours`: vehicles, then obstacles.
"""

import jax
import jax.numpy as jnp
from jax import Array

from jaxhighway.actions import LANE_LEFT, LANE_RIGHT, meta_actions, speed_targets
from jaxhighway.constants import TAU_PURSUIT, VEHICLE_LENGTH_MARGIN
from jaxhighway.controller import slip_sine, speed_control, tangent_of_slip
from jaxhighway.idm import desired_gap, free_road_term
from jaxhighway.lanes import (
    LaneTable,
    heading_at,
    is_reachable_from,
    local_coordinates,
)
from jaxhighway.linear_vehicle import linear_acceleration, linear_steering_tangent
from jaxhighway.network_neighbours import Geometry, Obstacles, geometry, neighbours
from jaxhighway.road_following import RoadTopology, follow_road
from jaxhighway.types import Vehicles
from jaxhighway.utils import not_zero


def _interaction(ego: Array, front: Array, d: Array, params, exact: bool, tau=None) -> Array:
    """a (d* / not_zero(d))^2 [m/s2] of ego rows behind front rows [speed, vx, vy, cos h,
    sin h] (..., 5), at lane distances d (...,); `tau`: the deciders' time gaps (N,)."""
    gap = desired_gap(ego[..., 0], ego[..., 1:3], ego[..., 3:5], front[..., 1:3], params.idm,
                      exact, tau)  # fmt: skip
    return params.idm.comfort_acc_max * jnp.power(gap / not_zero(d), 2)


def idm_accelerations(
    g: Geometry, delta: Array, front: Array, rear: Array, params, exact,
    behavior=None, linear_target: Array | None = None,
):  # fmt: skip
    """The accelerations that the vehicles' decisions need, each vehicle i predicting
    with its own model (highway-env's `self.acceleration(ego, front)`): the IDM with its
    exponent delta_i, or its linear controller where `behavior` says so.

    Args:
        g: the frame's geometry.
        delta: (N,) exponents.
        front: (Q, N) front objects of each vehicle on Q lanes (-1: none).
        rear: (R, N) rear objects on the first R <= Q of those lanes.
        behavior: the vehicles' `Behavior` rows, None for an IDM-only road.
        linear_target: (N,) the target speed a linear model reads of each vehicle (its
            speed where it has none), with `behavior`.

    Returns:
        (me_front (Q, N): i behind its front on each lane; rear_front (R, N): i's rear
        behind i's front on that lane; rear_me (R, N): i's rear behind i), [m/s2]. The
        IDM gives 0 where the ego is none or an obstacle and the free-road term where the
        front is none; a linear model predicts an obstacle ego too (speed 0, target 0).

    Source: highway_env/vehicle/behavior.py::IDMVehicle.acceleration,
    LinearVehicle.acceleration
    """
    n = g.speed_ratio.shape[0]
    num_objects = g.position.shape[0]
    slots = jnp.arange(n)
    table = jnp.concatenate([g.speed[:, None], g.velocity, g.direction], axis=-1)  # (O, 5)
    flat_d = g.lane_distance.reshape(-1)
    has_front, f = front >= 0, jnp.maximum(front, 0)
    rear_vehicle, e = (rear >= 0) & (rear < n), jnp.clip(rear, 0, n - 1)
    r_front = f[: rear.shape[0]]
    tau = None if behavior is None else behavior.time_wanted
    # Free-road terms: the deciding vehicle's and its rears', all with its exponent.
    ratios = jnp.concatenate([g.speed_ratio[None], g.speed_ratio[e]])
    free = free_road_term(ratios, delta, params, exact)
    free_me, free_rear = free[0], free[1:]
    me_rows, front_rows, rear_rows = table[:n], table[f], table[e]

    def interaction(ego, front, d):
        return _interaction(ego, front, d, params, exact, tau)

    me_front = free_me - interaction(me_rows, front_rows, flat_d[slots * num_objects + f])
    me_front = jnp.where(has_front, me_front, free_me)
    rear_front = free_rear - interaction(
        rear_rows, front_rows[: rear.shape[0]], flat_d[e * num_objects + r_front]
    )
    rear_front = jnp.where(has_front[: rear.shape[0]], rear_front, free_rear)
    rear_me = free_rear - interaction(rear_rows, me_rows, flat_d[e * num_objects + slots])
    rear_front = jnp.where(rear_vehicle, rear_front, 0.0)
    rear_me = jnp.where(rear_vehicle, rear_me, 0.0)
    if behavior is None:
        return me_front, rear_front, rear_me

    speed = g.speed
    target = jnp.concatenate([linear_target, jnp.zeros(num_objects - n, speed.dtype)])
    has_rear, o = rear >= 0, jnp.maximum(rear, 0)  # any object, obstacles included

    def linear(ego, has_ego, front, has_front, d):
        return linear_acceleration(
            behavior.acceleration, speed[ego], target[ego], speed[front], d, has_ego,
            has_front, tau, params.idm.distance_wanted, exact,
        )  # fmt: skip

    by_linear = (
        linear(slots, True, f, has_front, flat_d[slots * num_objects + f]),
        linear(o, has_rear, r_front, has_front[: rear.shape[0]], flat_d[o * num_objects + r_front]),
        linear(o, has_rear, slots, True, flat_d[o * num_objects + slots]),
    )
    return tuple(
        jnp.where(behavior.linear, a_linear, a_idm)
        for a_linear, a_idm in zip(by_linear, (me_front, rear_front, rear_me), strict=True)
    )


def mobil(me_front, rear_front, rear_me, side: int, params, planned=None, right_way=None,
          gain=None):  # fmt: skip
    """Whether MOBIL recommends each vehicle's move to the lane of row `side` of the
    `idm_accelerations` (row 0 is the current lane); `gain`: the deciders' own
    LANE_CHANGE_MIN_ACC_GAIN (N,), default `params.mobil`'s.

    Vehicles whose route head names a lane (`planned`, (N,) bool) skip the advantage
    test: they move only towards that lane (`right_way`, (N,) bool: the sign of the move
    equals the sign of the route's lane minus the target's) without braking harder than
    the imposed limit themselves.

    Source: highway_env/vehicle/behavior.py::IDMVehicle.mobil
    """
    m = params.mobil
    new_following_a = rear_front[side]
    new_following_pred_a = rear_me[side]
    safe = ~(new_following_pred_a < -m.lane_change_max_braking_imposed)
    self_pred_a = me_front[side]
    self_a = me_front[0]
    old_following_a = rear_me[0]
    old_following_pred_a = rear_front[0]
    jerk = (
        self_pred_a
        - self_a
        + m.politeness
        * (new_following_pred_a - new_following_a + old_following_pred_a - old_following_a)
    )
    gain = m.lane_change_min_acc_gain if gain is None else gain
    advantage = ~(jerk < gain)
    if planned is not None:
        towards_plan = right_way & ~(self_pred_a < -m.lane_change_max_braking_imposed)
        advantage = jnp.where(planned, towards_plan, advantage)
    return safe & advantage


def apply_meta_action(
    v: Vehicles, controlled, action: Array, params, config, lanes: LaneTable,
    topo: RoadTopology, exact: bool,
) -> Vehicles:  # fmt: skip
    """The controlled vehicles' targets after their meta-actions: `follow_road`, then
    FASTER/SLOWER on the speed grid, LANE_LEFT/RIGHT to the side lane of the target lane
    (clipped to its road) where it is reachable.

    Source: highway_env/vehicle/controller.py::MDPVehicle.act, ControlledVehicle.act
    """
    meta = meta_actions(action, config)
    v = speed_targets(v, controlled, meta, params, config)
    position = v.position[controlled]
    route = None if v.route is None else jax.tree.map(lambda a: a[controlled], v.route)
    target, route = follow_road(lanes, topo, v.target_lane_index[controlled], position, exact,
                                route)  # fmt: skip
    left, right = topo.left[target], topo.right[target]
    side = jnp.where(meta == LANE_RIGHT, right, jnp.where(meta == LANE_LEFT, left, -1))
    candidate = jnp.where(side >= 0, side, target)
    rows = lanes.take(candidate)
    s, r = local_coordinates(rows, position, exact)
    change = ((meta == LANE_LEFT) | (meta == LANE_RIGHT)) & is_reachable_from(rows, s, r)
    target = jnp.where(change, candidate, target)
    if route is not None:
        route = v.route.replace(head=v.route.head.at[controlled].set(route.head))
    return v.replace(target_lane_index=v.target_lane_index.at[controlled].set(target),
                     route=route)  # fmt: skip


def _abort_lane_changes(g, v, old_target, target, check, params, exact) -> Array:
    """Final targets of vehicles mid-change on their road, resolved in list order: vehicle
    i returns to its lane if another vehicle j, not on i's target lane, targets it too
    (with its new target if j < i has acted, its old one otherwise) at 0 < d < d*(i, j).

    Source: highway_env/vehicle/behavior.py::IDMVehicle.change_lane_policy
    """
    n = v.speed.shape[0]
    slots = jnp.arange(n)
    rank = jnp.cumsum(check.astype(jnp.int32)) - 1
    tau = None if v.behavior is None else v.behavior.time_wanted[:, None]  # i's own T
    gap = desired_gap(
        g.speed[:n, None], g.velocity[:n, None], g.direction[:n, None], g.velocity[None, :n],
        params.idm, exact, tau,
    )  # fmt: skip
    d = g.lane_distance[:n, :n]
    near = (slots[None, :] != slots[:, None]) & (d > 0) & (d < gap)  # (i, j)

    def body(k, target):
        i = jnp.argmax(check & (rank == k))
        seen = jnp.where(slots < i, target, old_target)
        hit = jnp.any(near[i] & (v.lane_index != target[i]) & (seen == target[i]))
        return target.at[i].set(jnp.where(hit, v.lane_index[i], target[i]))

    return jax.lax.fori_loop(0, jnp.sum(check.astype(jnp.int32)), body, target)


def act(
    v: Vehicles, obstacles: Obstacles, params, lanes: LaneTable, topo: RoadTopology,
    direction: Array, exact: bool, coordinates: tuple[Array, Array] | None = None,
    lane_changes: bool = True, controlled_follow_road: bool = True,
) -> tuple[Vehicles, Array, Array]:  # fmt: skip
    """Every vehicle's `act()` of one frame, in `road.vehicles` order.

    Controlled vehicles follow the road; traffic vehicles (not crashed) follow the road,
    then either resolve their ongoing lane change or, when their timer fires, try the left
    then the right lane with MOBIL; then their model's acceleration on the current lane
    (and the target lane while changing). Where `v.behavior` is given, each traffic
    vehicle decides and steers with its own model (`jaxhighway.behaviors`: the IDM or
    LinearVehicle's controllers), predicting the others with it too.

    `coordinates`: as `geometry`'s. `lane_changes=False`: IDM vehicles skip their whole
    lane-change policy (no MOBIL, no abort, no timer reset). Absent vehicles
    (`v.present`) get no acceleration and no steering. `controlled_follow_road=False`:
    the controlled vehicles are plain kinematic Vehicles (no target lane, no route), whose
    acceleration and steering the caller sets from their command.

    Returns:
        (vehicles with new targets and timers, tan of the steering angle (N,),
        acceleration (N,) [m/s2]).
    """
    n = v.speed.shape[0]
    slots = jnp.arange(n, dtype=jnp.int32)
    g = geometry(v, obstacles, lanes, topo, direction, exact, coordinates)
    acting = ~v.is_controlled & ~v.crashed
    follows = (v.is_controlled & controlled_follow_road) | acting
    old_target = v.target_lane_index
    route = v.route
    followed, popped = follow_road(lanes, topo, old_target, v.position, exact, route)
    target = jnp.where(follows, followed, old_target)
    planned = right_way = None
    if route is not None:
        route = route.replace(head=jnp.where(follows, popped.head, route.head))
        _, route_id, nonempty = route.at_head()
        planned = nonempty & (route_id >= 0)
    lane = v.lane_index
    mid_change = acting & (lane != target) & lane_changes
    fire = acting & ~mid_change & (params.mobil.lane_change_delay < v.timer) & lane_changes
    timer = jnp.where(fire, 0.0, v.timer)

    behavior, linear_target, gain = v.behavior, None, None
    if behavior is not None:
        # `getattr(ego, "target_speed", ego.speed)`: a kinematic Vehicle has no target.
        kinematic = v.is_controlled & ~controlled_follow_road
        linear_target = jnp.where(kinematic, v.speed, v.target_speed)
        gain = behavior.lane_change_min_acc_gain
    models = (behavior, linear_target)
    if lane_changes:
        left, right = topo.left[lane], topo.right[lane]
        query = jnp.stack([lane, jnp.maximum(left, 0), jnp.maximum(right, 0), target])
        front, rear = neighbours(g, query)  # (4, N)
        me_front, rear_front, rear_me = idm_accelerations(g, v.delta, front, rear[:3], params,
                                                          exact, *models)  # fmt: skip
        for side, candidate in ((1, left), (2, right)):
            c = jnp.maximum(candidate, 0)
            s, r = g.lane_s[c, slots], g.lane_r[c, slots]
            reachable = ~lanes.forbidden[c] & (jnp.abs(r) <= 2 * lanes.width[c])
            reachable = reachable & (s >= 0) & (s < lanes.length[c] + VEHICLE_LENGTH_MARGIN)
            change = fire & (candidate >= 0) & reachable & ~(jnp.abs(v.speed) < 1)
            if route is not None:
                target_id = topo.lane_local[target]
                right_way = jnp.sign(topo.lane_local[c] - target_id) == jnp.sign(
                    route_id - target_id
                )
            change = change & mobil(me_front, rear_front, rear_me, side, params, planned,
                                    right_way, gain)  # fmt: skip
            target = jnp.where(change, candidate, target)

        check = mid_change & (topo.road[lane] == topo.road[target])
        target = _abort_lane_changes(g, v, old_target, target, check, params, exact)
        which = jnp.where(target == lane, 0, jnp.where(target == left, 1,
                          jnp.where(target == right, 2, 3)))  # fmt: skip
    else:  # only the current and target lanes' leaders matter; no rears, no MOBIL
        front, _ = neighbours(g, jnp.stack([lane, target]))
        me_front, _, _ = idm_accelerations(g, v.delta, front, front[:0], params, exact,
                                           *models)  # fmt: skip
        which = jnp.where(target == lane, 0, 1)

    rows = lanes.take(target)
    s, r = g.lane_s[target, slots], g.lane_r[target, slots]
    future = heading_at(rows, s + v.speed * TAU_PURSUIT, exact)
    tan_steering = tangent_of_slip(slip_sine(r, future, v.heading, v.speed, exact), exact)
    if behavior is not None:
        linear = linear_steering_tangent(behavior.steering, r, future, v.heading, v.speed, exact)
        tan_steering = jnp.where(behavior.linear & ~v.is_controlled, linear, tan_steering)

    acc = me_front[0]
    acc_target = jnp.take_along_axis(me_front, which[None], axis=0)[0]
    acc = jnp.where(lane != target, jnp.minimum(acc, acc_target), acc)
    acc = jnp.clip(acc, -params.idm.acc_max, params.idm.acc_max)
    acc = jnp.where(v.is_controlled, speed_control(v.speed, v.target_speed), acc)
    if v.present is not None:  # absent vehicles stand still (placed at speed 0)
        acc, tan_steering = jnp.where(v.present, acc, 0.0), jnp.where(v.present, tan_steering, 0.0)
    new = v.replace(target_lane_index=target.astype(jnp.int32), timer=timer, route=route)
    return new, tan_steering, acc
