"""jaxhighway's formulas against highway-env's own functions on thousands of random inputs.

Everything here runs with jax_enable_x64 on (module-wide `x64` fixture). highway-env's
functions are called on highway-env vehicles whose attributes are overwritten with random
values; the jaxhighway kernels get the same values, vmapped. Tolerance 1e-12 (abs + rel);
booleans must be equal except within 1e-9 of a decision threshold.
"""

import helpers as H
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from highway_env import utils as hwu

import jaxhighway
from jaxhighway import controller as jctrl
from jaxhighway import idm as jidm
from jaxhighway import road as jroad
from jaxhighway import utils as ju
from jaxhighway.types import Vehicles
from parity.state_translate import vehicles_from_highway_env

pytestmark = pytest.mark.usefixtures("x64")


def _mix(rng, n, *parts):
    """Concatenate (fraction, sampler) parts to n samples, shuffled."""
    out = []
    for frac, sampler in parts:
        out.append(np.asarray(sampler(max(1, int(round(frac * n)))), np.float64))
    x = np.concatenate(out)[:n]
    if x.size < n:
        x = np.concatenate([x, parts[0][1](n - x.size)])
    return rng.permutation(x)


# =========================================================================== utils
def test_lmap():
    rng = np.random.default_rng(0)
    n = 5000
    v = rng.uniform(-500, 500, n)
    x0 = rng.uniform(-300, 50, n)
    x1 = x0 + rng.uniform(0.1, 400, n)
    y0 = rng.uniform(-5, 5, n)
    y1 = y0 + rng.choice([-1.0, 1.0], n) * rng.uniform(0.1, 10, n)
    want = np.array(
        [
            hwu.lmap(*a)
            for a in zip(v, zip(x0, x1, strict=True), zip(y0, y1, strict=True), strict=True)
        ]
    )
    got = jax.jit(lambda v, a, b, c, d: ju.lmap(v, (a, b), (c, d)))(v, x0, x1, y0, y1)
    H.assert_close("lmap", got, want, inputs={"v": v, "x0": x0, "x1": x1, "y0": y0, "y1": y1})
    # The constant ranges the env uses (observation normalisation, reward), under jit.
    for x_rng, y_rng in [((-200.0, 200.0), (-1, 1)), ((-16.0, 16.0), (-1, 1)),
                         ((-80.0, 80.0), (-1, 1)), ((20.0, 30.0), (0, 1)),
                         ((-1.0, 0.5), (0, 1))]:  # fmt: skip
        vv = np.concatenate([v, [0.0, x_rng[0], x_rng[1]]])
        want = np.array([hwu.lmap(a, list(x_rng), list(y_rng)) for a in vv])
        got = jax.jit(lambda a, x_rng=x_rng, y_rng=y_rng: ju.lmap(a, x_rng, y_rng))(vv)
        H.assert_close(f"lmap{x_rng}->{y_rng}", got, want, inputs={"v": vv})


def test_not_zero():
    rng = np.random.default_rng(1)
    n = 5000
    eps_ulps = np.nextafter(0.01, 1.0), np.nextafter(0.01, 0.0)
    x = _mix(
        rng, n,
        (0.4, lambda k: rng.uniform(-1, 1, k)),
        (0.3, lambda k: rng.uniform(-0.02, 0.02, k)),
        (0.2, lambda k: rng.uniform(-1e3, 1e3, k)),
        (0.1, lambda k: rng.choice([0.0, -0.0, 0.01, -0.01, *eps_ulps,
                                    -eps_ulps[0], -eps_ulps[1], 1e-300, -1e-300], k)),
    )  # fmt: skip
    for eps in (1e-2, 0.5):
        want = np.array([hwu.not_zero(float(a), eps) for a in x])
        got = jax.jit(lambda a, eps=eps: ju.not_zero(a, eps))(x)
        H.assert_close(f"not_zero(eps={eps})", got, want, atol=0, rtol=0, inputs={"x": x})


def test_wrap_to_pi():
    rng = np.random.default_rng(2)
    n = 5000
    x = _mix(
        rng, n,
        (0.6, lambda k: rng.uniform(-50, 50, k)),
        (0.2, lambda k: rng.uniform(-4, 4, k)),
        (0.2, lambda k: rng.integers(-12, 13, k) * np.pi),
    )  # fmt: skip
    want = np.array([hwu.wrap_to_pi(float(a)) for a in x])
    got = np.asarray(jax.jit(ju.wrap_to_pi)(x))
    # At the discontinuity (x = (2k + 1) pi) both -pi and ~pi are correct answers; compare
    # there modulo 2 pi.
    at_jump = np.abs(np.abs(want) - np.pi) < 1e-9
    got_cmp = np.where(at_jump & (np.abs(got - want) > np.pi), got - np.sign(got) * 2 * np.pi, got)
    H.assert_close("wrap_to_pi", got_cmp, want, inputs={"x": x})
    assert np.all((got >= -np.pi) & (got <= np.pi))


# =========================================================================== road
@pytest.mark.parametrize("lanes_count", [1, 3, 4, 5])
def test_lane_coordinates_on_lane_reachability(lanes_count):
    hw = H.make_hw("highway-v0", {"lanes_count": lanes_count, "vehicles_count": 1})
    net = hw.unwrapped.road.network
    rng = np.random.default_rng(10 + lanes_count)
    n = 3000
    k = rng.integers(0, lanes_count, n)
    x = _mix(
        rng, n,
        (0.6, lambda m: rng.uniform(-20, 10020, m)),
        (0.4, lambda m: rng.choice([-5.0, 0.0, 9997.5, 10000.0, 10005.0], m)
         + rng.choice([0.0, 0.0, 1e-7, -1e-7, 0.5, -0.5], m)),
    )  # fmt: skip
    y = _mix(
        rng, n,
        (0.6, lambda m: rng.uniform(-12, 4 * lanes_count + 8, m)),
        (0.4, lambda m: 4.0 * rng.integers(0, lanes_count, m)
         + rng.choice([2.0, -2.0, 3.0, -3.0, 8.0, -8.0, 2.0 + 1e-9, -3.0 - 1e-9], m)),
    )  # fmt: skip
    heading = rng.uniform(-10, 10, n)
    pos = np.stack([x, y], -1)
    want = {f: [] for f in ("s", "r", "on", "on1", "reach", "closest", "on_road")}
    for p, kk, h in zip(pos, k, heading, strict=True):
        lane = net.get_lane(H.lane_id(kk))
        s, r = lane.local_coordinates(p)
        want["s"].append(s)
        want["r"].append(r)
        want["on"].append(lane.on_lane(p))
        want["on1"].append(lane.on_lane(p, margin=1))
        want["reach"].append(lane.is_reachable_from(p))
        closest = net.get_closest_lane_index(p, h)
        want["closest"].append(closest[2])
        want["on_road"].append(net.get_lane(closest).on_lane(p))

    @jax.jit
    def f(pos, k, heading):
        s, r = jroad.local_coordinates(pos, k)
        closest = jroad.closest_lane_index(pos, heading, lanes_count)
        return {
            "s": s, "r": r, "on": jroad.on_lane(s, r), "on1": jroad.on_lane(s, r, margin=1.0),
            "reach": jroad.is_reachable_from(s, r), "closest": closest,
            "on_road": jroad.is_on_road(pos, closest),
        }  # fmt: skip

    got = f(pos, k, heading)
    inputs = {"x": x, "y": y, "lane": k, "heading": heading}
    # Straight lanes along x: local coordinates are exact (s = x, r = y - 4k), so every
    # comparison, even exactly at a threshold, must agree bit for bit.
    H.assert_close("local_coordinates.s", got["s"], want["s"], atol=0, rtol=0, inputs=inputs)
    H.assert_close("local_coordinates.r", got["r"], want["r"], atol=0, rtol=0, inputs=inputs)
    for name in ("on", "on1", "reach", "on_road"):
        H.assert_bools(name, got[name], want[name], inputs=inputs)
    H.assert_equal("closest_lane_index", got["closest"], want["closest"], inputs=inputs)


# =========================================================================== IDM
def _idm_cases(rng, n):
    near0 = lambda m: rng.uniform(-0.02, 0.02, m)  # noqa: E731
    return {
        "delta": _mix(rng, n, (0.9, lambda m: rng.uniform(3.5, 4.5, m)),
                      (0.1, lambda m: np.full(m, 4.0))),
        "x": rng.uniform(0, 1000, n),
        "d": _mix(rng, n, (0.8, lambda m: rng.uniform(-5, 120, m)), (0.15, near0),
                  (0.05, lambda m: np.zeros(m))),
        "y": rng.uniform(-2, 14, n),
        "fy": rng.uniform(-2, 14, n),
        "h": _mix(rng, n, (0.8, lambda m: rng.uniform(-0.5, 0.5, m)),
                  (0.2, lambda m: rng.uniform(-np.pi, np.pi, m))),
        "fh": _mix(rng, n, (0.8, lambda m: rng.uniform(-0.5, 0.5, m)),
                   (0.2, lambda m: rng.uniform(-np.pi, np.pi, m))),
        "v": _mix(rng, n, (0.9, lambda m: rng.uniform(-5, 45, m)), (0.1, near0)),
        "fv": rng.uniform(-5, 45, n),
        "target": _mix(rng, n, (0.8, lambda m: rng.uniform(-5, 45, m)), (0.1, near0),
                       (0.1, lambda m: np.zeros(m))),
    }  # fmt: skip


def test_idm_acceleration_and_desired_gap():
    hw = H.make_hw("highway-v0", {"vehicles_count": 3})
    road = hw.unwrapped.road
    decider, ego, front = road.vehicles[1], road.vehicles[2], road.vehicles[3]
    env, params = jaxhighway.make("highway-v0")
    rng = np.random.default_rng(20)
    n = 4000
    c = _idm_cases(rng, n)
    want = {"acc": [], "acc_free": [], "gap": []}
    for i in range(n):
        decider.DELTA = c["delta"][i]
        H.set_vehicle(road, ego, (c["x"][i], c["y"][i]), c["h"][i], c["v"][i],
                      target_speed=c["target"][i])  # fmt: skip
        H.set_vehicle(road, front, (c["x"][i] + c["d"][i], c["fy"][i]), c["fh"][i], c["fv"][i])
        want["acc"].append(decider.acceleration(ego_vehicle=ego, front_vehicle=front))
        want["acc_free"].append(decider.acceleration(ego_vehicle=ego, front_vehicle=None))
        want["gap"].append(decider.desired_gap(ego, front))

    @jax.jit
    def f(c):
        # The simulator's own path: IDM rows of egos and fronts, then the shared terms.
        n = c["v"].shape[0]
        x = jnp.concatenate([c["x"], c["x"] + c["d"]])
        vehicles = Vehicles(
            position=jnp.stack([x, jnp.zeros_like(x)], -1),
            heading=jnp.concatenate([c["h"], c["fh"]]),
            speed=jnp.concatenate([c["v"], c["fv"]]),
            target_speed=jnp.concatenate([c["target"], c["fv"]]),
            **{k: jnp.zeros(2 * n, t) for k, t in _UNUSED_FIELDS.items()},
            impact=jnp.zeros((2 * n, 2)),
        )
        table = jidm.idm_table(vehicles, params)
        ego, front = table[:n], table[n:]
        free = jidm.free_road_term(ego[:, jidm.RATIO], c["delta"], params)

        def acc(has_front):
            return jidm.acceleration(free, ego, front, True, has_front, params)

        gap = jidm.desired_gap(
            c["v"], ego[:, jidm.VX : jidm.VY + 1], ego[:, jidm.COS : jidm.SIN + 1],
            front[:, jidm.VX : jidm.VY + 1], params.idm,
        )  # fmt: skip
        return {"acc": acc(True), "acc_free": acc(False), "gap": gap}

    # highway-env computes the front x as the float sum x + d too, so d is reproduced.
    d_actual = (c["x"] + c["d"]) - c["x"]
    c_jax = dict(c, d=d_actual)
    got = f(c_jax)
    for name in want:
        H.assert_close(f"IDM {name}", got[name], want[name], inputs=c)


_UNUSED_FIELDS = {
    "lane_index": jnp.int32, "target_lane_index": jnp.int32, "speed_index": jnp.int32,
    "timer": float, "delta": float, "crashed": bool, "has_impact": bool,
    "check_collisions": bool, "is_controlled": bool,
}  # fmt: skip


def test_idm_pair_acceleration_slots():
    """`pair_acceleration` on slot indices: missing ego (-1) gives 0, missing front the
    free-road term, an MDP ego its target speed, and the decider's own DELTA is used."""
    hw = H.make_hw("highway-v0", {"vehicles_count": 3})
    u = hw.unwrapped
    road = u.road
    env, params = jaxhighway.make("highway-v0")
    rng = np.random.default_rng(21)
    n = 600
    cases, states = [], []
    for _ in range(n):
        for v in road.vehicles:
            H.set_vehicle(road, v, (rng.uniform(0, 120), rng.uniform(-1, 13)),
                          rng.uniform(-0.3, 0.3), rng.uniform(0, 40))  # fmt: skip
            if v is not road.vehicles[0]:
                v.target_speed = rng.uniform(15, 35)
                v.DELTA = rng.uniform(3.5, 4.5)
        decider = int(rng.integers(1, 4))
        ego = int(rng.choice([-1, 0, 1, 2, 3]))
        front = int(rng.choice([-1, 0, 1, 2, 3]))
        dv = road.vehicles[decider]
        want = dv.acceleration(
            ego_vehicle=None if ego < 0 else road.vehicles[ego],
            front_vehicle=None if front < 0 else road.vehicles[front],
        )
        cases.append((decider, ego, front, want))
        states.append(vehicles_from_highway_env(hw))
    vehicles = H.stack_trees(states)
    decider, ego, front, want = (np.array(a) for a in zip(*cases, strict=True))
    got = jax.jit(jax.vmap(lambda v, a, b, c: H.jh_pair_acceleration(v, a, b, c, params)))(
        vehicles, decider, ego, front
    )
    H.assert_close("pair_acceleration", got, want,
                   inputs={"decider": decider, "ego": ego, "front": front})  # fmt: skip


# =========================================================================== controllers
def test_steering_and_speed_control():
    hw = H.make_hw("highway-v0", {"vehicles_count": 1})
    road = hw.unwrapped.road
    v = road.vehicles[1]  # an IDMVehicle: ControlledVehicle.steering_control
    rng = np.random.default_rng(30)
    n = 4000
    near0 = lambda m: rng.uniform(-0.02, 0.02, m)  # noqa: E731
    c = {
        "x": rng.uniform(0, 2000, n),
        "y": rng.uniform(-4, 16, n),
        "h": _mix(rng, n, (0.6, lambda m: rng.uniform(-0.6, 0.6, m)),
                  (0.4, lambda m: rng.uniform(-7, 7, m))),
        "v": _mix(rng, n, (0.8, lambda m: rng.uniform(-40, 40, m)), (0.15, near0),
                  (0.05, lambda m: np.zeros(m))),
        "lane": rng.integers(0, 4, n),
        "target_speed": rng.uniform(-10, 45, n),
    }  # fmt: skip
    want_steer, want_acc = [], []
    for i in range(n):
        H.set_vehicle(road, v, (c["x"][i], c["y"][i]), c["h"][i], c["v"][i])
        want_steer.append(v.steering_control(H.lane_id(c["lane"][i])))
        want_acc.append(v.speed_control(c["target_speed"][i]))
    pos = np.stack([c["x"], c["y"]], -1)
    got_steer = jax.jit(jctrl.steering_control)(pos, c["h"], c["v"], c["lane"])
    got_acc = jax.jit(jctrl.speed_control)(c["v"], c["target_speed"])
    H.assert_close("steering_control", got_steer, want_steer, inputs=c)
    H.assert_close("speed_control", got_acc, want_acc, inputs=c)
    # What the frame loop uses: the tangent, from identities instead of arctan/tan.
    got_tan = jax.jit(jctrl.steering_tangent)(pos, c["h"], c["v"], c["lane"])
    H.assert_close("steering_tangent", got_tan, np.tan(want_steer), inputs=c)


@pytest.mark.parametrize(
    "target_speeds",
    [
        [20.0, 25.0, 30.0],
        [10.0, 15.0, 20.0, 25.0, 30.0, 35.0],
        [0.0, 40.0],
        [18.0, 21.5, 25.0, 28.5],
    ],
)
def test_speed_to_index(target_speeds):
    hw = H.make_hw("highway-v0", {"vehicles_count": 1})
    ego = hw.unwrapped.road.vehicles[0]
    ts = np.asarray(target_speeds)
    ego.target_speeds = ts
    rng = np.random.default_rng(31)
    n = 3000
    mids = (ts[1:] + ts[:-1]) / 2
    speed = _mix(
        rng, n,
        (0.7, lambda m: rng.uniform(ts[0] - 10, ts[-1] + 10, m)),
        (0.2, lambda m: rng.choice(mids, m)),
        (0.1, lambda m: rng.choice(ts, m)),
    )  # fmt: skip
    want = np.array([int(ego.speed_to_index(s)) for s in speed])
    got = jax.jit(jctrl.speed_to_index)(speed, jnp.asarray(ts))
    H.assert_equal(f"speed_to_index{target_speeds}", got, want, inputs={"speed": speed})


# =========================================================================== SAT
def test_polygon_intersection():
    hw = H.make_hw("highway-v0", {"vehicles_count": 1})
    road = hw.unwrapped.road
    va, vb = road.vehicles[0], road.vehicles[1]
    rng = np.random.default_rng(40)
    n = 4000
    rows = []
    for _ in range(n):
        kind = rng.random()
        pa = np.array([rng.uniform(0, 100), rng.uniform(0, 12)])
        aligned = kind < 0.15
        if aligned:  # highway-like: aligned, same lane, exact bumper distances
            ha = hb = 0.0
            pb = pa + np.array([rng.choice([-5.0, 5.0, 4.9, -4.9, 5.1, 6.0]), 0.0])
        else:
            pb = pa + np.array([rng.uniform(-7, 7), rng.uniform(-3.5, 3.5)])
            small = kind < 0.7
            ha = rng.uniform(-0.3, 0.3) if small else rng.uniform(-np.pi, np.pi)
            hb = rng.uniform(-0.3, 0.3) if small else rng.uniform(-np.pi, np.pi)
        sa, sb = rng.uniform(-5, 40), rng.uniform(-5, 40)
        dt = rng.choice([1 / 15, 0.2])
        H.set_vehicle(road, va, pa, ha, sa)
        H.set_vehicle(road, vb, pb, hb, sb)
        poly_a, poly_b = va.polygon(), vb.polygon()
        da, db = va.velocity * dt, vb.velocity * dt
        inter, will, trans = hwu.are_polygons_intersecting(poly_a, poly_b, da, db)

        def flags(shift, poly_a=poly_a, poly_b=poly_b, da=da, db=db):
            r = hwu.are_polygons_intersecting(poly_a, poly_b + shift, da, db)
            return (r[0], r[1])

        # Axis-aligned rectangles project exactly, so there even touching cases (a zero
        # interval distance) must agree; elsewhere skip cases within 1e-9 of a flip.
        robust = aligned or H.hw_is_robust(flags, [np.zeros(2)], lambda args, d: [args[0] + d])
        rows.append((pa, ha, pb, hb, poly_a[:4], poly_b[:4], da, db, inter, will,
                     np.zeros(2) if trans is None else trans, robust))  # fmt: skip
    pa, ha, pb, hb, A, B, da, db, inter, will, trans, robust = (
        np.array(x) for x in zip(*rows, strict=True)
    )
    g_inter, g_will, g_trans = jax.jit(jax.vmap(H.jh_polygons_intersecting))(A, B, da, db)
    inputs = {
        "pos_a": pa,
        "heading_a": ha,
        "pos_b": pb,
        "heading_b": hb,
        "disp_a": da,
        "disp_b": db,
    }
    assert 0.1 < inter.mean() < 0.9 and 0.1 < will.mean() < 0.9, "degenerate SAT inputs"
    H.assert_bools("SAT intersecting", g_inter, inter, near=~robust, inputs=inputs)
    H.assert_bools("SAT will_intersect", g_will, will, near=~robust, inputs=inputs)
    both = robust & np.asarray(g_will) & will
    H.assert_close("SAT translation", np.where(both[:, None], g_trans, 0),
                   np.where(both[:, None], trans, 0), inputs=inputs)  # fmt: skip
    # The centre/heading form used outside bit_exact: same flags and translation.
    r_inter, r_will, r_trans = jax.jit(jax.vmap(H.jh_rectangles_intersecting))(
        pa, ha, pb, hb, da, db
    )
    H.assert_bools("rectangles intersecting", r_inter, inter, near=~robust, inputs=inputs)
    H.assert_bools("rectangles will_intersect", r_will, will, near=~robust, inputs=inputs)
    both = robust & np.asarray(r_will) & will
    H.assert_close("rectangles translation", np.where(both[:, None], r_trans, 0),
                   np.where(both[:, None], trans, 0), inputs=inputs)  # fmt: skip
    # The rectangles themselves.
    corners = jax.jit(H.jh_corners)(np.concatenate([pa, pb]), np.concatenate([ha, hb]))
    H.assert_close("rect_corners", corners, np.concatenate([A, B]),
                   inputs={"position": np.concatenate([pa, pb])})  # fmt: skip
