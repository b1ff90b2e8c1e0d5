"""Lane geometry of road networks: a fixed-shape lane table and its kernels. Port of
highway_env/road/lane.py::AbstractLane, StraightLane, SineLane and CircularLane and of
road/road.py::RoadNetwork.get_closest_lane_index (highway-env 1.12.1).

A `LaneTable` holds L lanes in highway-env's graph iteration order (so that argmin ties
fall as in `get_closest_lane_index`), one row per lane, built on the host by
`jaxhighway.network.RoadNetwork.freeze`. Every kernel computes in the operation order of
highway-env's NumPy code; with `exact`, transcendentals are NumPy's own (see
`jaxhighway.numerics`), so float64 results are bit-identical.

Kernels take a table whose leaves have leading lane axes (`table.take(lane_ids)` gathers
the rows of dynamic lane ids) and evaluate only the branches of the lane kinds present in
the road (`kinds`, static).
"""

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax import Array

from jaxhighway import trig
from jaxhighway.constants import VEHICLE_LENGTH_MARGIN
from jaxhighway.numerics import dot2, elementwise
from jaxhighway.utils import divide, wrap_to_pi

STRAIGHT, SINE, CIRCULAR = 0, 1, 2
STATIC_FIELDS = ("kinds", "lane_kinds", "centre_groups")


@struct.dataclass
class LaneTable:
    """Lanes as rows of arrays, shape (..., ) per lane (L lanes at the top level).

    Attributes:
        kind: int32 STRAIGHT, SINE or CIRCULAR.
        start: (..., 2) [m] start A of straight and sine lanes, centre of circular ones.
        direction, direction_lateral: (..., 2) unit direction d of straight and sine
            lanes (of the chord for sine lanes) and the normal (-d_y, d_x); zero for
            circular lanes.
        heading: [rad] heading of straight and sine lanes (of the chord), start phase
            of circular ones.
        length: [m] |B - A| (the chord for sine lanes), or R (end - start phase) delta.
        width: [m].
        amplitude, pulsation, phase: sine lanes' [m], [rad/m], [rad] (0 elsewhere).
        radius: [m] circular lanes' radius (1 elsewhere).
        clockwise: circular lanes' delta, +1 clockwise (on screen) or -1 (1 elsewhere).
        speed_limit: [m/s].
        forbidden: bool, not reachable by lane changes.
        kinds: static tuple of the kinds present in the road (or in these rows).
        lane_kinds: static kind of each lane of the table (empty for gathered rows).
        centre_groups: static, for each lane of the table, the first circular lane with
            the same centre (-1 for other kinds; empty for gathered rows): positions are
            located once per centre (one arctan2 and norm for a whole roundabout).
            Centres must stay equal within a group (`check_centre_groups`).
    """

    kind: Array
    start: Array
    direction: Array
    direction_lateral: Array
    heading: Array
    length: Array
    width: Array
    amplitude: Array
    pulsation: Array
    phase: Array
    radius: Array
    clockwise: Array
    speed_limit: Array
    forbidden: Array
    kinds: tuple[int, ...] = struct.field(pytree_node=False, default=(STRAIGHT,))
    lane_kinds: tuple[int, ...] = struct.field(pytree_node=False, default=())
    centre_groups: tuple[int, ...] = struct.field(pytree_node=False, default=())

    @property
    def num_lanes(self) -> int:
        return self.kind.shape[-1]

    def take(self, lane: Array) -> "LaneTable":
        """Rows of the lanes `lane` (any int shape S): leaves of shape (*S, ...).

        The float leaves are gathered as one packed row each (one gather instead of one
        per leaf: XLA:CPU's gathers cost per index, nearly whatever the row width).
        """
        lane = jnp.asarray(lane)
        floats = {k: v for k, v in self._fields().items() if jnp.issubdtype(v.dtype, jnp.floating)}
        widths = [1 if v.ndim == 1 else v.shape[1] for v in floats.values()]
        packed = jnp.concatenate([v.reshape(v.shape[0], -1) for v in floats.values()], axis=1)
        rows = packed[lane]
        out, start = {}, 0
        for (name, leaf), width in zip(floats.items(), widths, strict=True):
            block = rows[..., start : start + width]
            out[name] = block[..., 0] if leaf.ndim == 1 else block
            start += width
        out["kind"] = self.kind[lane]
        out["forbidden"] = self.forbidden[lane]
        return LaneTable(**out, kinds=self.kinds)

    def check_centre_groups(self) -> None:
        """Raise if circular lanes grouped as concentric (`centre_groups`) have different
        centres (a table edited after `table_from_rows`); no check on traced values."""
        if isinstance(self.start, jax.core.Tracer) or not self.centre_groups:
            return
        start = np.asarray(self.start)
        for lane, first in enumerate(self.centre_groups):
            if first >= 0 and not np.array_equal(start[lane], start[first]):
                raise ValueError(
                    f"circular lanes {first} and {lane} were concentric when the lane table "
                    "was built and no longer are; rebuild it with table_from_rows"
                )

    def of_kind(self, kind: int) -> tuple[np.ndarray, "LaneTable"]:
        """(lane ids, their rows) of the lanes of one kind, with only that kind's branch."""
        ids = np.array([k for k, lk in enumerate(self.lane_kinds) if lk == kind], np.int32)
        rows = jax.tree.map(lambda a: a[ids], self)
        return ids, rows.replace(kinds=(kind,), lane_kinds=(kind,) * len(ids), centre_groups=())

    def _fields(self) -> dict[str, Array]:
        return {f: getattr(self, f) for f in self.__dataclass_fields__ if f not in STATIC_FIELDS}

    def lanes_axis(self, ndim: int) -> "LaneTable":
        """The table broadcast against (..., L) queries with `ndim` leading axes."""
        return jax.tree.map(
            lambda a: a.reshape((1,) * ndim + a.shape) if a.ndim == 1 else a[(None,) * ndim],
            self,
        )


def _select(kind: Array, kinds: tuple[int, ...], values: dict[int, Array]) -> Array:
    """The value of each lane's kind among the kinds present (one branch: no select)."""
    out = values[kinds[0]]
    for k in kinds[1:]:
        mask = kind == k
        out = jnp.where(mask[..., None] if out.ndim > mask.ndim else mask, values[k], out)
    return out


def _opaque(lane: LaneTable, exact: bool) -> LaneTable:
    """With `exact`, the lanes hidden from XLA's algebraic simplifier: with constant lanes
    it would fold expressions such as (h + w) - h into w, which rounds differently."""
    return jax.lax.optimization_barrier(lane) if exact else lane


def _sine_offset(lane: LaneTable, s: Array, exact: bool) -> Array:
    """a sin(omega s + phi) [m] (NumPy's sin with `exact`)."""
    if exact:  # XLA's float64 sin is NumPy's bit for bit
        return lane.amplitude * jnp.sin(lane.pulsation * s + lane.phase)
    return lane.amplitude * trig.cos_sin(lane.pulsation * s + lane.phase)[1]


def local_coordinates(lane: LaneTable, position: Array, exact: bool = False) -> tuple[Array, Array]:
    """(s, r) [m] of positions (..., 2) on lanes with rows of shape (...,).

    s is the longitudinal coordinate (the chord's projection on sine lanes, the arc on
    circular ones, which wraps to [-pi R, pi R) around the start phase), r the lateral
    one, positive to the right of the travel direction on screen.

    Source: highway_env/road/lane.py::StraightLane/SineLane/CircularLane.local_coordinates
    """
    lane = _opaque(lane, exact)
    kinds = lane.kinds
    out_s, out_r = {}, {}
    delta = position - lane.start
    if STRAIGHT in kinds or SINE in kinds:
        d, n = lane.direction, lane.direction_lateral
        s = dot2(delta[..., 0], delta[..., 1], d[..., 0], d[..., 1], exact)
        r = dot2(delta[..., 0], delta[..., 1], n[..., 0], n[..., 1], exact)
        out_s[STRAIGHT], out_r[STRAIGHT] = s, r
        if SINE in kinds:
            out_s[SINE], out_r[SINE] = s, r - _sine_offset(lane, s, exact)
    if CIRCULAR in kinds:
        out_s[CIRCULAR], out_r[CIRCULAR] = _on_circle(lane, *_polar(delta, exact), exact)
    return _select(lane.kind, kinds, out_s), _select(lane.kind, kinds, out_r)


def _polar(delta: Array, exact: bool) -> tuple[Array, Array]:
    """(arctan2, norm) of offsets (..., 2) from a circle's centre."""
    phi = elementwise(lambda xp, y, x: xp.arctan2(y, x), delta[..., 1], delta[..., 0], exact=exact)
    return phi, jnp.sqrt(dot2(delta[..., 0], delta[..., 1], delta[..., 0], delta[..., 1], exact))


def _on_circle(lane: LaneTable, phi: Array, distance: Array, exact: bool):
    """(s, r) on circular lanes from a point's polar coordinates about their centre."""
    phi = lane.heading + wrap_to_pi(phi - lane.heading, exact)
    return lane.clockwise * (phi - lane.heading) * lane.radius, lane.clockwise * (
        lane.radius - distance
    )


def position_at(lane: LaneTable, s: Array, r: Array, exact: bool = False) -> Array:
    """World positions (..., 2) [m] of local coordinates (s, r) (...,) on the lanes.

    Source: highway_env/road/lane.py::StraightLane/SineLane/CircularLane.position
    """
    lane = _opaque(lane, exact)
    kinds = lane.kinds
    out = {}

    def linear(r):
        return lane.start + s[..., None] * lane.direction + r[..., None] * lane.direction_lateral

    if STRAIGHT in kinds:
        out[STRAIGHT] = linear(r)
    if SINE in kinds:
        out[SINE] = linear(r + _sine_offset(lane, s, exact))
    if CIRCULAR in kinds:
        phi = divide(lane.clockwise * s, lane.radius) + lane.heading
        # XLA's float64 cos and sin are NumPy's bit for bit; the polynomial ones are faster.
        cos_sin = jnp.stack([jnp.cos(phi), jnp.sin(phi)] if exact else trig.cos_sin(phi), -1)
        out[CIRCULAR] = lane.start + (lane.radius - r * lane.clockwise)[..., None] * cos_sin
    return _select(lane.kind, kinds, out)


def heading_at(lane: LaneTable, s: Array, exact: bool = False) -> Array:
    """Lane heading [rad] at longitudinal coordinates s (...,).

    Source: highway_env/road/lane.py::StraightLane/SineLane/CircularLane.heading_at
    """
    lane = _opaque(lane, exact)
    kinds = lane.kinds
    out = {}
    if STRAIGHT in kinds:
        out[STRAIGHT] = jnp.broadcast_to(
            lane.heading, jnp.broadcast_shapes(lane.heading.shape, s.shape)
        )
    if SINE in kinds:
        slope = elementwise(
            lambda xp, a, w, s, p: xp.arctan(a * w * xp.cos(w * s + p)),
            lane.amplitude, lane.pulsation, s, lane.phase, exact=exact,
        )  # fmt: skip
        out[SINE] = lane.heading + slope
    if CIRCULAR in kinds:
        phi = divide(lane.clockwise * s, lane.radius) + lane.heading
        out[CIRCULAR] = phi + jnp.pi / 2 * lane.clockwise
    return _select(lane.kind, kinds, out)


def on_lane(lane: LaneTable, s: Array, r: Array, margin: float = 0.0) -> Array:
    """Whether local coordinates lie on the lane, within `margin` [m] laterally (bool).

    Source: highway_env/road/lane.py::AbstractLane.on_lane
    """
    return (jnp.abs(r) <= lane.width / 2 + margin) & (
        (s >= -VEHICLE_LENGTH_MARGIN) & (s < lane.length + VEHICLE_LENGTH_MARGIN)
    )


def is_reachable_from(lane: LaneTable, s: Array, r: Array) -> Array:
    """Whether a lane change may target the lane from local coordinates (s, r) (bool).

    Source: highway_env/road/lane.py::AbstractLane.is_reachable_from
    """
    close = (jnp.abs(r) <= 2 * lane.width) & ((s >= 0) & (s < lane.length + VEHICLE_LENGTH_MARGIN))
    return ~lane.forbidden & close


def after_end(lane: LaneTable, s: Array) -> Array:
    """Whether s [m] is past the lane's end minus half a vehicle (bool).

    Source: highway_env/road/lane.py::AbstractLane.after_end
    """
    return s > lane.length - VEHICLE_LENGTH_MARGIN / 2


def distance(lane: LaneTable, s: Array, r: Array) -> Array:
    """|r| + max(s - L, 0) + max(-s, 0) [m], zero only on the centre segment.

    Source: highway_env/road/lane.py::AbstractLane.distance
    """
    return jnp.abs(r) + jnp.maximum(s - lane.length, 0) + jnp.maximum(0 - s, 0)


def local_angle(lane: LaneTable, heading: Array, s: Array, exact: bool = False) -> Array:
    """wrap(heading - lane heading at s) [rad].

    Source: highway_env/road/lane.py::AbstractLane.local_angle
    """
    return wrap_to_pi(heading - heading_at(lane, s, exact), exact)


def closest_lane(table: LaneTable, position: Array, heading: Array, exact: bool = False) -> Array:
    """Lane id minimising `distance_with_heading` over every lane, first on ties (int32).

    Args:
        table: the road's lanes (L,).
        position: (..., 2) [m]; heading: (...,) [rad].
        exact: NumPy's rounding.

    Source: highway_env/road/road.py::RoadNetwork.get_closest_lane_index and
    road/lane.py::AbstractLane.distance_with_heading
    """
    s, r = on_every_lane(table, position, exact)
    return closest_lane_from(table, s, r, heading, exact)


def closest_lane_from(table: LaneTable, s: Array, r: Array, heading: Array, exact: bool = False):
    """`closest_lane` from the positions' `on_every_lane` coordinates s, r (..., L) [m]."""
    columns = {}
    for kind in table.kinds:
        ids, rows = table.of_kind(kind)
        lanes = rows.lanes_axis(heading.ndim)
        s_k, r_k = s[..., ids], r[..., ids]
        angle = jnp.abs(local_angle(lanes, heading[..., None], s_k, exact))
        d = distance(lanes, s_k, r_k) + 1.0 * angle
        for k, lane in enumerate(ids):
            columns[int(lane)] = d[..., k]
    return first_argmin(jnp.stack([columns[lane] for lane in range(table.num_lanes)], -1))


def on_every_lane(table: LaneTable, position: Array, exact: bool = False) -> tuple[Array, Array]:
    """Local coordinates (s, r) (..., L) [m] of positions (..., 2) on every lane of the
    table, each kind's branch evaluated on its own lanes only (sine lanes need a sin,
    circular ones an arctan2 and a norm, once per centre)."""
    columns = {}
    for kind in table.kinds:
        ids, rows = table.of_kind(kind)
        lanes = rows.lanes_axis(position.ndim - 1)
        if kind == CIRCULAR and table.centre_groups:
            s, r = _on_concentric(table, ids, lanes, position, exact)
        else:
            s, r = local_coordinates(lanes, position[..., None, :], exact)
        for k, lane in enumerate(ids):
            columns[int(lane)] = (s[..., k], r[..., k])
    lanes = range(table.num_lanes)
    return tuple(jnp.stack([columns[lane][i] for lane in lanes], -1) for i in range(2))


def _on_concentric(table, ids, lanes, position, exact):
    """`local_coordinates` on the circular lanes `ids` (rows `lanes`), locating the
    positions once per group of concentric lanes (`centre_groups`)."""
    groups = [table.centre_groups[int(lane)] for lane in ids]
    firsts = sorted(set(groups))
    centres = table.start[np.array(firsts)]  # (G, 2)
    if exact:
        centres = jax.lax.optimization_barrier(centres)
    phi, distance = _polar(position[..., None, :] - centres, exact)  # (..., G)
    column = np.array([firsts.index(g) for g in groups])
    lanes = _opaque(lanes, exact)
    return _on_circle(lanes, phi[..., column], distance[..., column], exact)


def first_argmin(values: Array) -> Array:
    """Index of the first minimum along the last (short, static) axis, int32 (...,).

    Unrolled into elementwise updates: XLA:CPU's reductions over a short minor axis are
    much slower.
    """
    best_value, best = values[..., 0], jnp.zeros(values.shape[:-1], jnp.int32)
    for k in range(1, values.shape[-1]):
        better = values[..., k] < best_value
        best_value = jnp.where(better, values[..., k], best_value)
        best = jnp.where(better, k, best)
    return best


def table_from_rows(rows: list[dict], dtype) -> LaneTable:
    """A `LaneTable` from per-lane dicts of its fields (host side)."""
    fields = [f for f in LaneTable.__dataclass_fields__ if f not in STATIC_FIELDS]
    arrays = {}
    for name in fields:
        values = np.asarray([row[name] for row in rows])
        if name == "kind":
            arrays[name] = jnp.asarray(values, jnp.int32)
        elif name == "forbidden":
            arrays[name] = jnp.asarray(values, bool)
        else:
            arrays[name] = jnp.asarray(values, dtype)
    lane_kinds = tuple(int(row["kind"]) for row in rows)
    groups = []
    for lane, row in enumerate(rows):
        same = [k for k in range(lane + 1) if lane_kinds[k] == CIRCULAR
                and np.array_equal(rows[k]["start"], row["start"])]  # fmt: skip
        groups.append(same[0] if lane_kinds[lane] == CIRCULAR else -1)
    return LaneTable(**arrays, kinds=tuple(sorted(set(lane_kinds))), lane_kinds=lane_kinds,
                     centre_groups=tuple(groups))  # fmt: skip
