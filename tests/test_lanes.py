"""Lane geometry and road-network topology against highway-env's own classes (float64)."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxhighway import lanes as L
from jaxhighway import network as N
from jaxhighway.road_following import follow_road, next_lane, topology


def _hw_lanes():
    from highway_env.road.lane import CircularLane, SineLane, StraightLane

    ours = [
        N.StraightLane([0, 4], [230, 4]),
        N.StraightLane([10, -3], [50, 27]),
        N.SineLane([150, 11.25], [230, 11.25], 3.25, 2 * np.pi / 160, np.pi / 2),
        N.CircularLane([0, 0], 20, np.deg2rad(90 - 24), np.deg2rad(-24), clockwise=False),
        N.CircularLane([500, 174], 150, 1.5 * np.pi, 2 * np.pi, clockwise=True),
    ]
    theirs = [
        StraightLane([0, 4], [230, 4]),
        StraightLane([10, -3], [50, 27]),
        SineLane([150, 11.25], [230, 11.25], 3.25, 2 * np.pi / 160, np.pi / 2),
        CircularLane([0, 0], 20, np.deg2rad(90 - 24), np.deg2rad(-24), clockwise=False),
        CircularLane([500, 174], 150, 1.5 * np.pi, 2 * np.pi, clockwise=True),
    ]
    return ours, theirs


def test_lane_kernels_equal_highway_env(x64):
    # Bit for bit with exact=True: in the FMA-free process of tests/bit_exact_checks.py.
    compare_lane_kernels(exact=False, tol=1e-9)


def compare_lane_kernels(exact: bool, tol: float) -> None:
    """Straight, sine and circular lanes' kernels against highway-env's on random points."""
    ours, theirs = _hw_lanes()
    net = N.RoadNetwork()
    for k, lane in enumerate(ours):
        net.add_lane(str(k), str(k + 1), lane)
    table = net.table(jnp.float64)
    rng = np.random.default_rng(0)
    for k, hw in enumerate(theirs):
        centre = hw.position(hw.length / 2, 0)
        points = centre + rng.uniform(-60, 60, (200, 2))
        s_hw, r_hw = np.array([hw.local_coordinates(p) for p in points]).T
        rows = table.take(jnp.full(len(points), k))
        s, r = jax.jit(lambda p, rows=rows: L.local_coordinates(rows, p, exact))(points)
        np.testing.assert_allclose(np.asarray(s), s_hw, atol=tol, rtol=0)
        np.testing.assert_allclose(np.asarray(r), r_hw, atol=tol, rtol=0)
        long = rng.uniform(-10, hw.length + 10, 200)
        lat = rng.uniform(-6, 6, 200)
        pos_hw = np.array([hw.position(a, b) for a, b in zip(long, lat, strict=True)])
        pos = L.position_at(rows, jnp.asarray(long), jnp.asarray(lat), exact)
        np.testing.assert_allclose(np.asarray(pos), pos_hw, atol=tol, rtol=0)
        heading_hw = np.array([hw.heading_at(a) for a in long])
        np.testing.assert_allclose(np.asarray(L.heading_at(rows, jnp.asarray(long), exact)),
                                   heading_hw, atol=tol, rtol=0)  # fmt: skip
        on_hw = np.array([hw.on_lane(p, margin=1.0) for p in points])
        np.testing.assert_array_equal(np.asarray(L.on_lane(rows, s, r, 1.0)), on_hw)
        reach_hw = np.array([hw.is_reachable_from(p) for p in points])
        np.testing.assert_array_equal(np.asarray(L.is_reachable_from(rows, s, r)), reach_hw)
        after_hw = np.array([hw.after_end(p) for p in points])
        np.testing.assert_array_equal(np.asarray(L.after_end(rows, s)), after_hw)


def _merge_networks():
    import gymnasium as gym
    import highway_env  # noqa: F401

    from jaxhighway.scenarios.merge import make_road

    hw = gym.make("merge-v0").unwrapped
    hw.reset(seed=0)
    net, _ = make_road()
    return net, hw.road.network


def test_merge_road_equals_highway_env(x64):
    net, hw_net = _merge_networks()
    spec = net.spec()
    names = [(f, t, i) for f, tos in hw_net.graph.items() for t, ls in tos.items()
             for i in range(len(ls))]  # fmt: skip
    assert list(spec.names) == names
    for name in names:
        ours, theirs = net.get_lane(name), hw_net.get_lane(name)
        assert type(ours).__name__ == type(theirs).__name__
        assert ours.length == theirs.length and ours.heading == theirs.heading
        np.testing.assert_array_equal(ours.start, theirs.start)
        assert ours.forbidden == theirs.forbidden and ours.speed_limit == theirs.speed_limit
        assert list(ours.line_types) == list(theirs.line_types)
        side = [spec.names[k] for k in (spec.left[spec.lane_id(name)],
                                         spec.right[spec.lane_id(name)]) if k >= 0]  # fmt: skip
        assert sorted(side) == sorted(hw_net.side_lanes(name))


def test_closest_and_next_lane_equal_highway_env(x64):
    net, hw_net = _merge_networks()
    spec, table = net.spec(), net.table(jnp.float64)
    topo = topology(spec, False, jnp.float64)
    rng = np.random.default_rng(1)
    points = np.stack([rng.uniform(-20, 480, 2000), rng.uniform(-4, 18, 2000)], -1)
    headings = rng.uniform(-0.5, 0.5, 2000)
    pairs = zip(points, headings, strict=True)
    want = [spec.lane_id(hw_net.get_closest_lane_index(p, h)) for p, h in pairs]
    got = jax.jit(lambda p, h: L.closest_lane(table, p, h))(points, headings)
    np.testing.assert_array_equal(np.asarray(got), want)
    # Continuations from every lane, at positions near its end.
    for name in spec.names:
        lane = net.get_lane(name)
        near_end = np.array([lane.position(lane.length - 1, r) for r in np.linspace(-3, 3, 7)])
        k = spec.lane_id(name)
        expected = [spec.lane_id(hw_net.next_lane(name, position=p)) for p in near_end]
        ids = jnp.full(len(near_end), k)
        np.testing.assert_array_equal(np.asarray(next_lane(table, topo, ids, near_end, False)[0]),
                                      expected)  # fmt: skip
        past = np.asarray(follow_road(table, topo, ids, near_end, False)[0])
        assert np.all(past == np.where([hw_net.get_lane(name).after_end(p) for p in near_end],
                                       expected, k))  # fmt: skip
