"""Collisions after a frame: which pairs are tested (broad phases), and what their
separating-axis tests (`jaxhighway.sat`) do to the vehicles. Port of highway_env/vehicle/
objects.py::RoadObject.handle_collisions/_is_colliding (highway-env 1.12.1)."""

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxhighway.constants import DIAGONAL
from jaxhighway.numerics import dot2
from jaxhighway.sat import polygons_intersecting, rect_corners, rectangles_intersecting
from jaxhighway.types import Vehicles

# SAT tests per pass where only the pairs that pass the pre-check are tested
# (`tests_where_tested`). Most frames of the road networks and of highway-fast-v0 have 0-2
# such pairs per env, exit-v0's queues ~5; 2 to 8 per pass ran as fast on exit-v0.
MAX_PAIR_TESTS = 2


def first_pairs(tested: Array, max_pairs: int) -> tuple[Array, Array, Array]:
    """The first `max_pairs` set entries of `tested`, in (position, offset) order.

    Args:
        tested: (window, n) bool, tested[k - 1, p] for the pair of sorted positions
            (p, p + k).
        max_pairs: static number of entries returned.

    Returns:
        (p, k, valid): (max_pairs,) int32 positions and offsets 1 .. window of the
        entries, and whether each is a real entry (unused slots repeat the last).

    A running count over the n positions (not over all window x n pairs) locates
    each entry's position; its offset is found among that position's window bits.
    """
    window, n = tested.shape
    per_position = jnp.sum(tested.astype(jnp.int32), axis=0)  # (n,)
    count = jnp.cumsum(per_position)
    q = jnp.arange(max_pairs, dtype=jnp.int32)
    p = jnp.sum((count[None, :] <= q[:, None]).astype(jnp.int32), axis=1)
    valid = p < n
    p = jnp.minimum(p, n - 1)
    bits = jnp.sum(tested.astype(jnp.int32) << jnp.arange(window, dtype=jnp.int32)[:, None], 0)
    # One gather for both the entries before p and p's window bits.
    packed = ((count - per_position) << window) | bits
    packed = packed[p]
    rank = q - (packed >> window)  # which of p's set bits
    bits = packed & ((1 << window) - 1)
    k = jnp.zeros(max_pairs, jnp.int32)
    seen = jnp.zeros(max_pairs, jnp.int32)
    for offset in range(window):
        bit = ((bits >> offset) & 1) == 1
        k = jnp.where(bit & (seen == rank), offset + 1, k)
        seen = seen + bit.astype(jnp.int32)
    return p, jnp.maximum(k, 1), valid


def _pair_tests(v: Vehicles, direction: Array, dt: float, i: Array, j: Array, exact: bool):
    """The exact swept test of pairs (i, j): (intersecting, will_intersect, translation)."""
    disp_i = v.speed[i, None] * direction[i] * dt
    disp_j = v.speed[j, None] * direction[j] * dt
    if exact:
        ci = rect_corners(v.position[i], v.heading[i], exact)
        cj = rect_corners(v.position[j], v.heading[j], exact)
        return polygons_intersecting(ci, cj, disp_i, disp_j, exact)
    return rectangles_intersecting(
        v.position[i], direction[i], v.position[j], direction[j], disp_i, disp_j
    )


def _pre_check(distance: Array, speed_lower: Array, dt: float) -> Array:
    """highway-env's spherical pre-check of a pair: ‖p_j - p_i‖ <= diagonal + speed_i dt,
    with the lower slot's signed speed."""
    return ~(distance > (DIAGONAL + DIAGONAL) / 2 + speed_lower * dt)


def _pair_outcome(n: int, i: Array, j: Array, inter: Array, will: Array, trans: Array):
    """The collision outcome of tested pairs (i < j), each pair once.

    Returns (crashed (n,), last_upper (n,), impact_upper (n, 2), last_lower (n,),
    impact_lower (n, 2)): crashes are an OR; vehicle k's impact comes from the last
    will-intersect pair of highway-env's loop order that involves it, the largest j > k
    (`last_upper`, impact +trans/2) if any, else the largest i < k (`last_lower`,
    -trans/2); -1 where there is none.
    """
    crashed = jnp.zeros(n, bool).at[i].max(inter).at[j].max(inter)
    upper = jnp.full(n, -1).at[i].max(jnp.where(will, j, -1))
    lower = jnp.full(n, -1).at[j].max(jnp.where(will, i, -1))
    from_upper = will & (upper[i] == j)
    from_lower = will & (lower[j] == i)
    zeros = jnp.zeros((n, 2), trans.dtype)
    impact_upper = zeros.at[i].add(jnp.where(from_upper[:, None], trans / 2, 0.0))
    impact_lower = zeros.at[j].add(jnp.where(from_lower[:, None], -trans / 2, 0.0))
    return crashed, upper, impact_upper, lower, impact_lower


def _combine(a: tuple, b: tuple) -> tuple:
    """The outcome of two disjoint sets of pairs (`_pair_outcome`'s layout): the later
    pair in loop order (larger index) wins each impact."""
    later_upper, later_lower = b[1] > a[1], b[3] > a[3]
    return (
        a[0] | b[0],
        jnp.maximum(a[1], b[1]),
        jnp.where(later_upper[:, None], b[2], a[2]),
        jnp.maximum(a[3], b[3]),
        jnp.where(later_lower[:, None], b[4], a[4]),
    )


def _apply_outcome(v: Vehicles, outcome: tuple) -> Vehicles:
    """Vehicles with a frame's collision outcome (`_pair_outcome`'s layout) applied:
    crashes added, and each impacted vehicle's pending impact replaced."""
    crashed, last_upper, impact_upper, last_lower, impact_lower = outcome
    has_upper, has_lower = last_upper >= 0, last_lower >= 0
    impact = jnp.where(has_upper[:, None], impact_upper, impact_lower)
    return v.replace(
        crashed=v.crashed | crashed,
        impact=jnp.where((has_upper | has_lower)[:, None], impact, v.impact),
        has_impact=v.has_impact | has_upper | has_lower,
    )


@jax.named_scope("collisions.handle_collisions")
def handle_collisions(
    vehicles: Vehicles,
    order: Array,
    dt: float,
    window: int,
    max_pairs: int,
    exact: bool = False,
    direction: Array | None = None,
    exhaustive: bool = True,
) -> tuple[Vehicles, Array]:
    """Collision checks of all pairs i < j after a frame, with highway-env's loop order.

    A pair is tested if either vehicle checks collisions and it passes the spherical
    pre-check ‖p_j - p_i‖ <= diagonal + speed_i dt (the lower slot's signed speed).

    Fast path: only pairs within `window` positions of each other in x order can pass
    unless vehicles are packed densely; of the pairs that pass, up to `max_pairs` run the
    exact SAT test. When either bound may have dropped a pair (a dense pile-up, a dense
    config), an exhaustive path runs instead: every pair of the frame is pre-checked and
    the ones that pass run the SAT test, `max_pairs` at a time, in a `while_loop` that
    runs no iteration otherwise. No pair is ever skipped. With `exhaustive=False` the
    fast path's outcome is returned as it is, with the flag saying whether it may be
    incomplete (the env then redoes the step with the exhaustive path, see
    `HighwayEnv._simulate`: one rare loop per env step costs less than one per frame).

    Args:
        vehicles: state after the kinematic step.
        order: (num_vehicles,) slots sorted by x (see `neighbours.resort`).
        dt: integration step [s].
        window: static number of x-order successors paired with each vehicle.
        max_pairs: static bound on SAT tests per iteration.
        exact: NumPy's rounding (see `jaxhighway.numerics`).
        direction: (num_vehicles, 2) (cos, sin) of the headings, if already computed.
        exhaustive: run the exhaustive path where the fast path's bounds are exceeded.

    Returns:
        (vehicles with `crashed`, `impact`, `has_impact` updated, () bool: whether the
        fast path's bounds were exceeded, so that the exhaustive path ran or was needed).

    Source: highway_env/vehicle/objects.py::RoadObject.handle_collisions
    """
    v = vehicles
    n = v.speed.shape[0]
    window = min(window, n - 1)
    if window < 1:
        return v, jnp.zeros((), bool)
    direction = v.direction if direction is None else direction

    # 1. Candidate pairs: each sorted position p with its successors p + 1 .. p + window,
    # from shifted slices of the sorted fields, (window, n). The fields are gathered in
    # one go (XLA:CPU's gathers cost per index, not per value).
    def padded(a, fill):  # slices of one padded array fuse into their consumers
        return jnp.concatenate([a, jnp.full((window + 1, *a.shape[1:]), fill, a.dtype)])

    def shifted(a_padded, k):
        return a_padded[k : k + n]

    f = v.position.dtype
    packed = jnp.stack(
        [v.position[:, 0], v.position[:, 1], v.speed, v.check_collisions.astype(f)], -1
    )[order]
    sorted_pos, sorted_speed, sorted_check = packed[:, :2], packed[:, 2], packed[:, 3] > 0
    xs = sorted_pos[:, 0]
    order_p, pos_p = padded(order, -1), padded(sorted_pos, 0)
    speed_p, check_p = padded(sorted_speed, 0), padded(sorted_check, False)
    rows = []
    for k in range(1, window + 1):
        other = shifted(order_p, k)
        lower_first = order < other
        delta = shifted(pos_p, k) - sorted_pos
        dist = jnp.sqrt(dot2(delta[:, 0], delta[:, 1], delta[:, 0], delta[:, 1], exact))
        speed_lower = jnp.where(lower_first, sorted_speed, shifted(speed_p, k))
        check = sorted_check | shifted(check_p, k)
        rows.append((other >= 0) & _pre_check(dist, speed_lower, dt) & check)
    tested = jnp.stack(rows)  # (window, n)
    # A pair beyond the window can pass the pre-check only if the window spans less than
    # the largest pre-check radius.
    reach = DIAGONAL + jnp.maximum(jnp.max(v.speed), 0) * dt
    span = shifted(padded(xs, jnp.inf), window + 1) - xs
    overflow = jnp.any(~(span > reach)) | (jnp.sum(tested.astype(jnp.int32)) > max_pairs)
    # 2. The exact test on up to max_pairs of the tested pairs, slots i < j.
    p, k, valid = first_pairs(tested, max_pairs)
    a, b = order[p], order[jnp.minimum(p + k, n - 1)]
    i, j = jnp.minimum(a, b), jnp.maximum(a, b)
    inter, will, trans = _pair_tests(v, direction, dt, i, j, exact)
    fast = _pair_outcome(n, i, j, inter & valid, will & valid, trans)
    if not exhaustive:
        return _apply_outcome(v, fast), overflow
    # 3. Where the fast path may have dropped a pair, the exhaustive path's outcome of
    # every pair replaces it.
    every = _all_pairs(v, direction, dt, max_pairs, exact, overflow)
    outcome = jax.tree.map(lambda e, f: jnp.where(overflow, e, f), every, fast)
    return _apply_outcome(v, outcome), overflow


def _all_pairs(v, direction, dt, max_pairs, exact, run):
    """The outcome (`_pair_outcome`'s layout) of every pair (i < j) of the frame, each
    pre-checked and, if it passes, SAT-tested, `max_pairs` per iteration of a while loop
    that starts only if `run` (else the empty outcome).

    Iteration c recomputes the (n, n) pre-check from loop-variant inputs and takes its
    pairs of rank c * max_pairs ...: nothing (n, n) is carried or can be hoisted out of
    the loop by XLA (that would be paid every frame), so the loop costs almost nothing
    when it does not run.
    """
    n = v.speed.shape[0]
    upper_triangle = jnp.arange(n)[:, None] < jnp.arange(n)[None, :]

    def pending_pairs(zero):  # (n * n,) bool, row-major (i, j)
        # `+ zero` makes every input loop-variant (XLA does not fold float x + 0).
        position = v.position + zero
        check = v.check_collisions.astype(zero.dtype) + zero
        delta = position[None, :, :] - position[:, None, :]
        dist = jnp.sqrt(dot2(delta[..., 0], delta[..., 1], delta[..., 0], delta[..., 1], exact))
        # Rows are the lower slot, whose signed speed the pre-check uses (as highway-env).
        near = _pre_check(dist, v.speed[:, None] + zero, dt)
        checked = (check[:, None] + check[None, :]) > 0
        return (upper_triangle & checked & near).reshape(-1)

    def cond(carry):
        _, chunk, total, _ = carry
        return run & ((chunk == 0) | (chunk * max_pairs < total))

    def body(carry):
        acc, chunk, _, zero = carry
        pending = pending_pairs(zero)
        rank = jnp.cumsum(pending.astype(jnp.int32)) - 1
        first = chunk * max_pairs
        mine = pending & (rank >= first) & (rank < first + max_pairs)
        flat = jnp.nonzero(mine, size=max_pairs, fill_value=0)[0]
        i, j = flat // n, flat % n
        valid = mine[flat]
        inter, will, trans = _pair_tests(v, direction, dt, i, j, exact)
        acc = _combine(acc, _pair_outcome(n, i, j, inter & valid, will & valid, trans))
        # zero * 0.5 stays 0 but is loop-variant: an unchanged carry would be seen as
        # invariant, and the pre-check hoisted out of the loop.
        return acc, chunk + 1, rank[-1] + 1, zero * 0.5

    zero_i = jnp.zeros((), jnp.int32)
    none, zeros = jnp.full(n, -1), jnp.zeros_like(v.impact)
    acc = (jnp.zeros(n, bool), none, zeros, none, zeros)
    init = (acc, zero_i, zero_i, jnp.zeros((), v.position.dtype))
    return jax.lax.while_loop(cond, body, init)[0]


def listed_pairs(num_vehicles: int, checking: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Every pair (i < j) that involves one of the `checking` slots, in loop order:
    (i, j) int32 arrays of length K (N - 1) - K (K - 1) / 2 for K checking slots."""
    pairs = sorted(
        {(min(c, o), max(c, o)) for c in checking for o in range(num_vehicles) if o != c}
    )
    i, j = zip(*pairs, strict=True) if pairs else ((), ())
    return np.asarray(i, np.int32), np.asarray(j, np.int32)


@jax.named_scope("collisions.handle_listed_collisions")
def handle_listed_collisions(
    vehicles: Vehicles,
    pairs: tuple[np.ndarray, np.ndarray],
    dt: float,
    exact: bool = False,
    direction: Array | None = None,
) -> Vehicles:
    """`handle_collisions` for a road where only a few slots check collisions (highway-
    fast-v0: the controlled vehicles): every pair that involves one of them is listed
    statically (`listed_pairs`), pre-checked and SAT-tested, so no bound can drop one.

    Args:
        vehicles: state after the kinematic step.
        pairs: static (i, j) slot arrays, i < j, from `listed_pairs`.
        dt: integration step [s].
        exact: NumPy's rounding (see `jaxhighway.numerics`).
        direction: (num_vehicles, 2) (cos, sin) of the headings, if already computed.

    Source: highway_env/vehicle/objects.py::RoadObject.handle_collisions
    """
    v = vehicles
    n = v.speed.shape[0]
    if len(pairs[0]) == 0:
        return v
    i, j = jnp.asarray(pairs[0]), jnp.asarray(pairs[1])
    inter, will, trans = tested_pairs(v, pairs, dt, exact, direction)
    return _apply_outcome(v, _pair_outcome(n, i, j, inter, will, trans))


def tests_where_tested(tests, tested: Array, max_tests: int) -> tuple[Array, Array, Array]:
    """The separating-axis `tests` of the set entries of `tested` only, `max_tests` per
    pass of a while loop that runs as many passes as the entries need (none without one).

    highway-env's pre-check rejects almost every pair of a frame, and a rejected pair has
    no effect: testing only the pairs that pass it, a few at a time, costs a few tests per
    frame instead of one per pair. Under `vmap` the loop runs as many passes as the env
    of the batch that needs the most. The results go back to their entries by a scatter
    (a (K, P) selection instead was up to 25x slower per pass, by shape, on XLA:CPU).

    Args:
        tests: function of (max_tests,) int32 entry indices to (intersecting (K,),
            will_intersect (K,), translation (K, 2)).
        tested: (P,) bool, the entries to test.
        max_tests: static number of entries per pass.

    Returns:
        (intersecting (P,), will_intersect (P,), translation (P, 2)): False, False and 0
        where an entry is not tested.
    """
    num = tested.shape[0]
    rank = jnp.cumsum(tested.astype(jnp.int32)) - 1  # (P,)
    total = rank[-1] + 1
    q = jnp.arange(max_tests, dtype=jnp.int32)

    def body(carry):
        first, inter, will, trans = carry
        mine = tested[None, :] & (rank[None, :] == first + q[:, None])  # (K, P)
        index = jnp.argmax(mine, axis=1).astype(jnp.int32)
        index = jnp.where(jnp.any(mine, axis=1), index, num)  # num: dropped
        k_inter, k_will, k_trans = tests(jnp.minimum(index, num - 1))
        inter = inter.at[index].set(k_inter, mode="drop")
        will = will.at[index].set(k_will, mode="drop")
        trans = trans.at[index].set(k_trans, mode="drop")
        return first + max_tests, inter, will, trans

    def cond(carry):
        return carry[0] < total

    dtype = jax.eval_shape(tests, q)[2].dtype
    init = (jnp.zeros((), jnp.int32), jnp.zeros(num, bool), jnp.zeros(num, bool),
            jnp.zeros((num, 2), dtype))  # fmt: skip
    _, inter, will, trans = jax.lax.while_loop(cond, body, init)
    return inter, will, trans


def tested_pairs(v: Vehicles, pairs, dt: float, exact: bool, direction: Array | None):
    """(intersecting, will_intersect, translation) of static pairs (i < j), masked by
    `check_collisions`, highway-env's pre-check and the vehicles' presence; only the
    pairs that pass are SAT-tested (`tests_where_tested`)."""
    direction = v.direction if direction is None else direction
    i, j = jnp.asarray(pairs[0]), jnp.asarray(pairs[1])
    delta = v.position[j] - v.position[i]
    dist = jnp.sqrt(dot2(delta[:, 0], delta[:, 1], delta[:, 0], delta[:, 1], exact))
    tested = (v.check_collisions[i] | v.check_collisions[j]) & _pre_check(dist, v.speed[i], dt)
    if v.present is not None:
        tested = tested & v.present[i] & v.present[j]
    return tests_where_tested(
        lambda k: _pair_tests(v, direction, dt, i[k], j[k], exact), tested, MAX_PAIR_TESTS
    )
