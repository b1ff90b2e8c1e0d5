"""MOBIL lane changes and the IDM vehicles' `act`. Port of
highway_env/vehicle/behavior.py::IDMVehicle.act, change_lane_policy and mobil
(highway-env 1.12.1)."""

import jax
import jax.numpy as jnp
from jax import Array

from jaxhighway.behaviors import Behavior
from jaxhighway.idm import (
    RATIO,
    desired_gap,
    free_road_term,
    idm_table,
    rows,
)
from jaxhighway.linear_vehicle import decider_acceleration
from jaxhighway.neighbours import NeighbourIndex, neighbour_positions
from jaxhighway.params import EnvParams
from jaxhighway.road import is_reachable_from, local_coordinates
from jaxhighway.types import Vehicles


def mobil(
    me: Array,
    free: tuple[Array, Array, Array],
    candidate: tuple[Array, Array],
    old: tuple[Array, Array],
    params: EnvParams,
    exact: bool = False,
    deciders: Behavior | None = None,
) -> Array:
    """Whether MOBIL recommends that each vehicle moves to its candidate lane.

    Every predicted acceleration uses the deciding vehicle's exponent `delta`, so the
    free-road terms of its followers are computed with it (`idm.free_road_term`).
    Neighbours are given as IDM rows (see `idm.idm_table`) with an existence mask;
    leading axes (e.g. a stack of candidate sides) broadcast.

    Args:
        me: (..., num_vehicles, 7) rows of the deciding vehicles.
        free: free-road terms with the deciding vehicle's `delta` of (the deciding
            vehicle (num_vehicles,), its new follower (..., num_vehicles), its old
            follower (..., num_vehicles)).
        candidate: ((rows, exists) of the front, (rows, exists) of the rear) on the
            candidate lanes, rows (..., num_vehicles, 7), exists (..., num_vehicles).
        old: the same on the current lane.
        params: env params.
        exact: NumPy's rounding (see `jaxhighway.numerics`).
        deciders: the deciding vehicles' behaviour rows (their models, time gaps and
            LANE_CHANGE_MIN_ACC_GAIN), None if every one is an IDM vehicle with
            `params.idm` and `params.mobil`'s constants.

    Returns:
        (..., num_vehicles) bool.

    Source: highway_env/vehicle/behavior.py::IDMVehicle.mobil
    """
    m = params.mobil
    (new_pre, has_new_pre), (new_fol, has_new_fol) = candidate
    (old_pre, has_old_pre), (old_fol, has_old_fol) = old
    self_free, new_fol_free, old_fol_free = free

    def acceleration(free, ego, front, has_ego, has_front):
        return decider_acceleration(deciders, free, ego, front, has_ego, has_front, params, exact)

    new_following_a = acceleration(new_fol_free, new_fol, new_pre, has_new_fol, has_new_pre)
    new_following_pred_a = acceleration(new_fol_free, new_fol, me, has_new_fol, True)
    safe = ~(new_following_pred_a < -m.lane_change_max_braking_imposed)
    self_pred_a = acceleration(self_free, me, new_pre, True, has_new_pre)
    self_a = acceleration(self_free, me, old_pre, True, has_old_pre)
    old_following_a = acceleration(old_fol_free, old_fol, me, has_old_fol, True)
    old_following_pred_a = acceleration(old_fol_free, old_fol, old_pre, has_old_fol, has_old_pre)
    jerk = (
        self_pred_a
        - self_a
        + m.politeness
        * (new_following_pred_a - new_following_a + old_following_pred_a - old_following_a)
    )
    gain = m.lane_change_min_acc_gain if deciders is None else deciders.lane_change_min_acc_gain
    return safe & ~(jerk < gain)


# The abort rule is evaluated for the mid-change vehicles only (a few per road), gathered
# in chunks of this many slots.
ABORT_CHUNK = 8


def chunk_of(mask: Array, rank: Array, start: Array, size: int) -> tuple[Array, Array]:
    """The set entries of `mask` with rank start .. start + size - 1, in slot order.

    Args:
        mask: (num_vehicles,) bool.
        rank: (num_vehicles,) int32, cumsum(mask) - 1 (hoisted out of loops by callers).
        start: () int32, rank of the chunk's first entry.
        size: chunk size (static).

    Returns:
        (slots (size,) int32, 0 past the last entry; one_hot (size, num_vehicles) bool,
        one_hot[m, i] iff slot i is the chunk's m-th entry).
    """
    slots = jnp.arange(mask.shape[0], dtype=jnp.int32)
    wanted = start + jnp.arange(size, dtype=jnp.int32)
    one_hot = mask[None, :] & (rank[None, :] == wanted[:, None])
    return jnp.sum(jnp.where(one_hot, slots[None, :], 0), axis=1), one_hot


def abort_lane_changes(
    vehicles: Vehicles,
    mid_change: Array,
    started_target: Array,
    params: EnvParams,
    exact: bool = False,
    direction: Array | None = None,
) -> Array:
    """Which mid-change vehicles abort, resolving highway-env's sequential act loop.

    Vehicle i (mid-change) aborts if some other vehicle j, not on i's target lane, also
    targets it and is ahead of i by 0 < d < desired_gap(i, j). Vehicles j < i have
    already acted this frame (their new target counts), vehicles j > i have not (their
    old target counts). Since an aborted vehicle can never cause an abort, the lower-
    triangular dependency is solved exactly by a fixed-point iteration that converges in
    at most (longest abort chain + 1) rounds. Each round evaluates the (i, j) predicate
    for the mid-change rows i only, `ABORT_CHUNK` rows at a time.

    Args:
        vehicles: the state before act (targets are the old targets).
        mid_change: (num_vehicles,) bool, acting IDM vehicles with lane != target.
        started_target: (num_vehicles,) int, the post-act target of vehicles that are not
            mid-change (MOBIL result, or unchanged).
        params: env params.
        exact: NumPy's rounding (see `jaxhighway.numerics`).
        direction: (num_vehicles, 2) (cos, sin) of the headings, if already computed.

    Returns:
        (num_vehicles,) bool abort flags.

    Source: highway_env/vehicle/behavior.py::IDMVehicle.change_lane_policy
    """
    n = vehicles.speed.shape[0]
    slots = jnp.arange(n, dtype=jnp.int32)
    lane, target = vehicles.lane_index, vehicles.target_lane_index
    direction = vehicles.direction if direction is None else direction
    velocity = vehicles.speed[:, None] * direction
    # Each vehicle's own time gap (its traffic model's), or params.idm's for all.
    time_wanted = None if vehicles.behavior is None else vehicles.behavior.time_wanted
    x = vehicles.position[:, 0]
    mid_rank = jnp.cumsum(mid_change.astype(jnp.int32)) - 1
    num_mid = mid_rank[-1] + 1

    def rows_of(who: Array) -> tuple[Array, Array]:
        """(static_hit, can_flip) rows (chunk, num_vehicles) of the queriers `who`."""
        d = x[None, :] - x[who][:, None]
        d_star = desired_gap(
            vehicles.speed[who][:, None],
            velocity[who][:, None],
            direction[who][:, None],
            velocity[None],
            params.idm,
            exact,
            None if time_wanted is None else time_wanted[who][:, None],
        )
        target_i = target[who][:, None]
        pair = (slots[None, :] != who[:, None]) & (lane[None, :] != target_i) & (d > 0)
        pair = pair & (d < d_star)
        earlier = slots[None, :] < who[:, None]
        # Targets of j as seen by i, when j does not abort.
        seen_if_kept = jnp.where(
            earlier & ~mid_change[None, :], started_target[None, :], target[None, :]
        )
        static_hit = pair & (seen_if_kept == target_i)
        # An earlier mid-change j that aborts shows its lane, which never equals i's target.
        return static_hit, static_hit & earlier & mid_change[None, :]

    def sweep(abort: Array) -> tuple[Array, Array]:
        """One fixed-point round over every mid-change row: (new abort, any flippable)."""

        def body(carry):
            start, new, flippable = carry
            who, one_hot = chunk_of(mid_change, mid_rank, start, ABORT_CHUNK)
            static_hit, can_flip = rows_of(who)
            hit = jnp.any(static_hit & ~(can_flip & abort[None, :]), axis=1)
            valid = jnp.any(one_hot, axis=1)
            new = new | jnp.any(one_hot & (hit & valid)[:, None], axis=0)
            flippable = flippable | jnp.any(can_flip & valid[:, None])
            return start + ABORT_CHUNK, new, flippable

        init = (jnp.zeros((), jnp.int32), jnp.zeros(n, bool), jnp.zeros((), bool))
        _, new, flippable = jax.lax.while_loop(lambda c: c[0] < num_mid, body, init)
        return new, flippable

    # Round 0 assumes every flippable earlier vehicle aborts; without flippable hits that
    # is already the fixed point (the common case).
    abort0, flippable = sweep(jnp.ones(n, bool))

    def round_(carry):
        abort, _ = carry
        new, _ = sweep(abort)
        return new, jnp.any(new != abort)

    abort, _ = jax.lax.while_loop(lambda c: c[1], round_, (abort0, flippable))
    return abort


@jax.named_scope("mobil.idm_act")
def idm_act(
    vehicles: Vehicles,
    index: NeighbourIndex,
    params: EnvParams,
    lanes_count: int,
    exact: bool = False,
    direction: Array | None = None,
) -> tuple[Vehicles, Array]:
    """IDM/MOBIL decisions and the IDM acceleration of the traffic for one frame.

    Controlled vehicles are passed through (their targets and timers untouched). The
    steering command of every vehicle is `steering_control` towards its new target.

    Args:
        vehicles: state after the frame's controlled-vehicle action.
        index: neighbour index of the current positions.
        params: env params.
        lanes_count: number of lanes (static).
        exact: NumPy's rounding (see `jaxhighway.numerics`).
        direction: (num_vehicles, 2) (cos, sin) of the headings, if already computed.

    Returns:
        (vehicles with new targets and timers, acceleration (num_vehicles,) [m/s2] for
        the IDM vehicles).

    Source: highway_env/vehicle/behavior.py::IDMVehicle.act
    """
    v = vehicles
    behavior = v.behavior
    acting = ~v.is_controlled & ~v.crashed
    lane = v.lane_index
    mid_change = acting & (lane != v.target_lane_index)

    # 1. One stacked neighbour query on the lanes any vehicle may use this frame: left,
    # right, current and the old target (the new target is always one of them). Rows
    # come from the x-sorted table, indexed by sorted position.
    left, right = jnp.clip(lane - 1, 0, lanes_count - 1), jnp.clip(lane + 1, 0, lanes_count - 1)
    lanes = jnp.stack([left, right, lane, v.target_lane_index])
    n = v.speed.shape[0]
    front, rear = neighbour_positions(index, lanes)  # (4, num_vehicles)
    rear = rear[:3]  # followers on the target lane are never needed
    direction = v.direction if direction is None else direction
    table = idm_table(v, params, direction, with_target=behavior is not None)
    sorted_table = table[index.order]
    front_rows = sorted_table[jnp.minimum(front, n - 1)]  # (4, num_vehicles, 7)
    rear_rows = rows(sorted_table, rear)  # (3, num_vehicles, 7)
    has_front, has_rear = front < n, rear >= 0
    # Free-road terms of each vehicle and of its followers on the left, right and current
    # lanes (for MOBIL), all with the vehicle's own exponent, in one evaluation.
    ratios = jnp.concatenate([table[None, :, RATIO], rear_rows[:, :, RATIO]])
    free = free_road_term(ratios, v.delta, params, exact)
    self_free = free[0]

    # 2. MOBIL for acting vehicles whose timer fired (left, then right: right wins).
    fire = acting & ~mid_change & (params.mobil.lane_change_delay < v.timer)
    candidate = lane[None, :] + jnp.array([-1, 1])[:, None]  # (2, num_vehicles)
    s, r = local_coordinates(v.position[None], candidate)
    recommended = mobil(
        table[None],
        (self_free, free[1:3], free[3]),
        ((front_rows[:2], has_front[:2]), (rear_rows[:2], has_rear[:2])),
        ((front_rows[2], has_front[2]), (rear_rows[2], has_rear[2])),
        params,
        exact,
        behavior,
    )
    change = (
        fire
        & (candidate >= 0)
        & (candidate < lanes_count)
        & is_reachable_from(s, r)
        & ~(jnp.abs(v.speed) < 1)
        & recommended
    )  # (2, num_vehicles)
    new_target = jnp.where(
        change[1], candidate[1], jnp.where(change[0], candidate[0], v.target_lane_index)
    )
    timer = jnp.where(fire, 0.0, v.timer)

    # 3. Mid-change abort rule, resolved in list order.
    abort = abort_lane_changes(v, mid_change, new_target, params, exact, direction)
    new_target = jnp.where(abort, lane, new_target)

    # 4. IDM on the current lane, and on the target lane while changing.
    which = jnp.where(
        new_target == v.target_lane_index, 3,
        jnp.where(new_target == lane, 2, jnp.where(new_target < lane, 0, 1)),
    )  # fmt: skip
    target_rows, has_target_front = front_rows[0], has_front[0]
    for k in (1, 2, 3):
        target_rows = jnp.where((which == k)[:, None], front_rows[k], target_rows)
        has_target_front = jnp.where(which == k, has_front[k], has_target_front)
    acc = decider_acceleration(
        behavior, self_free, table, front_rows[2], True, has_front[2], params, exact
    )
    acc_target = decider_acceleration(
        behavior, self_free, table, target_rows, True, has_target_front, params, exact
    )
    acc = jnp.where(lane != new_target, jnp.minimum(acc, acc_target), acc)
    acc = jnp.clip(acc, -params.idm.acc_max, params.idm.acc_max)
    new_state = v.replace(target_lane_index=new_target.astype(jnp.int32), timer=timer)
    return new_state, acc
