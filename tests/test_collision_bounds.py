"""The collision test never skips a pair: where the fast path's bounds (x-order window,
SAT tests per frame) could drop one, the step is redone with the exhaustive path.
Trajectories with tiny bounds (the exhaustive path almost every step) and with bounds
covering every pair agree on a config dense enough to exceed the default bounds (the
issue's 2 lanes, density 3, 50 vehicles: bit-exact lock-step runs of it are in
parity/DIVERGENCES.md item 5)."""

import jax
import numpy as np
import pytest

import jaxhighway
from jaxhighway.types import Vehicles

DENSE = {"vehicles_density": 3, "lanes_count": 2, "vehicles_count": 50}


def rollout(window: int, max_pairs: int, num_envs: int = 4, steps: int = 8):
    env, params = jaxhighway.make("highway-v0", DENSE)
    env.collision_window, env.max_collision_pairs = window, max_pairs
    keys = jax.random.split(jax.random.key(0), num_envs)
    actions = jax.random.randint(jax.random.key(1), (steps, num_envs), 0, 5)
    _, state = jax.vmap(env.reset_env, in_axes=(0, None))(keys, params)

    def body(state, action):
        _, state, _, _, _, info = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))(
            keys, state, action, params
        )
        return state, (state.vehicles, info["collision_exhaustive"])

    return jax.jit(lambda s: jax.lax.scan(body, s, actions)[1])(state)


@pytest.mark.slow  # moved out of the default suite (its time budget); run with -m slow
@pytest.mark.usefixtures("x64")
def test_bounds_do_not_change_the_trajectories():
    n = DENSE["vehicles_count"] + 1
    want, _ = rollout(n - 1, n * (n - 1) // 2)  # every pair in the fast path
    for window, max_pairs in ((1, 1),):  # the exhaustive path in nearly every step
        got, exhaustive = rollout(window, max_pairs)
        assert np.asarray(exhaustive).mean() > 0.5, "the exhaustive path should run here"
        for field in ("crashed", "lane_index", "target_lane_index", "has_impact"):
            np.testing.assert_array_equal(
                np.asarray(getattr(got, field)), np.asarray(getattr(want, field)),
                err_msg=f"{field} with bounds ({window}, {max_pairs})",
            )  # fmt: skip
        for field in ("position", "speed", "heading", "impact"):
            np.testing.assert_allclose(
                np.asarray(getattr(got, field)), np.asarray(getattr(want, field)),
                rtol=0, atol=1e-9, err_msg=f"{field} with bounds ({window}, {max_pairs})",
            )  # fmt: skip


@pytest.mark.slow  # moved out of the default suite (its time budget); run with -m slow
@pytest.mark.usefixtures("x64")
def test_listed_pairs_equal_the_sorted_broad_phase():
    """highway-fast-v0 (traffic does not check collisions) lists the pairs with the ego
    statically; trajectories equal those of the sorted broad phase with every pair."""

    def run(listed: bool):
        env, params = jaxhighway.make("highway-fast-v0", {"vehicles_density": 3, "lanes_count": 2})
        assert env.listed_collision_pairs is not None
        if not listed:
            n = env.env_config.num_vehicles
            env.listed_collision_pairs = None
            env.collision_window, env.max_collision_pairs = n - 1, n * (n - 1) // 2
        keys = jax.random.split(jax.random.key(3), 8)
        actions = jax.random.randint(jax.random.key(4), (12, 8), 0, 5)
        _, state = jax.vmap(env.reset_env, in_axes=(0, None))(keys, params)

        def body(state, action):
            _, state, *_ = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))(
                keys, state, action, params
            )
            return state, state.vehicles

        return jax.jit(lambda s: jax.lax.scan(body, s, actions)[1])(state)

    got, want = run(True), run(False)
    assert np.asarray(want.crashed).any()
    for field in ("crashed", "lane_index", "has_impact"):
        np.testing.assert_array_equal(np.asarray(getattr(got, field)),
                                      np.asarray(getattr(want, field)), err_msg=field)  # fmt: skip
    for field in ("position", "speed", "heading", "impact"):
        np.testing.assert_allclose(np.asarray(getattr(got, field)),
                                   np.asarray(getattr(want, field)), rtol=0, atol=1e-9,
                                   err_msg=field)  # fmt: skip


def _highway_env_pairs(position, heading, speed, obstacles, dt):
    """highway-env's `_is_colliding` of every vehicle pair (i < j) then of every (vehicle,
    obstacle) entry, from one state: (intersecting, will_intersect, translation)."""
    from highway_env.vehicle.kinematics import Vehicle
    from highway_env.vehicle.objects import Obstacle

    vehicles = [Vehicle(None, p, h, s) for p, h, s in zip(position, heading, speed, strict=True)]
    others = [Obstacle(None, p, h) for p, h in obstacles]
    n = len(vehicles)
    pairs = [(vehicles[a], vehicles[b]) for a in range(n) for b in range(a + 1, n)]
    pairs += [(v, o) for v in vehicles for o in others]
    out = [a._is_colliding(b, dt) for a, b in pairs]
    inter, will, trans = zip(*out, strict=True)
    return (
        np.array(inter),
        np.array(will),
        np.array([np.zeros(2) if t is None else np.asarray(t, float) for t in trans]),
    )


@pytest.mark.parametrize("exact", [False, True])
@pytest.mark.usefixtures("x64")
def test_only_passing_pairs_are_tested_and_their_outcome_is_highway_envs(exact):
    """The SAT tests run only where highway-env's pre-check passes, two per pass of a
    loop: inside the user's vmap, with envs where no pair passes and envs piled up so that
    several passes run, every vehicle pair's and every (vehicle, obstacle) entry's
    outcome equals highway-env's `_is_colliding` (bit for bit with `exact` in a process
    whose XLA does not contract multiply-adds, `numerics.BIT_EXACT_XLA_FLAG`)."""
    import jax.numpy as jnp

    from jaxhighway import collisions, network_collisions, numerics
    from jaxhighway.network_neighbours import Obstacles

    num_envs, n, dt = 6, 7, 1 / 15
    rng = np.random.default_rng(5)
    x = rng.uniform(0, 10, (num_envs, n))
    x[:2] = 50 + 40 * np.arange(n) + x[:2]  # envs 0-1: every vehicle far from the others
    position = np.stack([x, rng.choice([0.0, 2.0, 4.0], (num_envs, n))], -1)
    heading = rng.uniform(-0.4, 0.4, (num_envs, n))
    speed = rng.uniform(0, 30, (num_envs, n))
    obstacles = [((3.0, 2.0), 0.0), ((8.0, 4.5), 0.3)]
    i, j = collisions.listed_pairs(n, tuple(range(n)))
    obstacle = Obstacles(position=jnp.array([p for p, _ in obstacles]),
                         heading=jnp.array([h for _, h in obstacles]))  # fmt: skip

    def outcome(p, h, s):
        d = jnp.stack([jnp.cos(h), jnp.sin(h)], -1)
        zeros, no = jnp.zeros(n, jnp.int32), jnp.zeros(n, bool)
        v = Vehicles(position=p, heading=h, speed=s, lane_index=zeros,
                     target_lane_index=zeros, target_speed=s, speed_index=zeros, timer=s * 0,
                     delta=s * 0, crashed=no, impact=p * 0, has_impact=no,
                     check_collisions=~no, is_controlled=no)  # fmt: skip
        pairs = collisions.tested_pairs(v, (i, j), dt, exact, d)
        with_obstacles = network_collisions.handle_obstacle_collisions(
            v, obstacle, dt, d, exact,
        )  # fmt: skip
        return pairs, with_obstacles

    (inter, will, trans), v = jax.jit(jax.vmap(outcome))(position, heading, speed)
    tol = 0 if exact and numerics.fma_contraction_off() else 1e-12
    piled = 0
    for e in range(num_envs):
        want = _highway_env_pairs(position[e], heading[e], speed[e], obstacles, dt)
        p = len(i)
        np.testing.assert_array_equal(np.asarray(inter[e]), want[0][:p])
        np.testing.assert_array_equal(np.asarray(will[e]), want[1][:p])
        np.testing.assert_allclose(np.asarray(trans[e]), want[2][:p], rtol=0, atol=tol)
        # Obstacles (after no vehicle pair): each vehicle's last obstacle entry wins.
        o_will = want[1][p:].reshape(n, len(obstacles))
        o_trans = want[2][p:].reshape(n, len(obstacles), 2)
        o_inter = want[0][p:].reshape(n, len(obstacles))
        np.testing.assert_array_equal(np.asarray(v.crashed[e]), o_inter.any(1))
        np.testing.assert_array_equal(np.asarray(v.has_impact[e]), o_will.any(1))
        last = np.where(o_will.any(1), (len(obstacles) - 1) - np.argmax(o_will[:, ::-1], 1), 0)
        for k in np.flatnonzero(o_will.any(1)):
            np.testing.assert_allclose(np.asarray(v.impact[e, k]), o_trans[k, last[k]],
                                       rtol=0, atol=tol)  # fmt: skip
        piled += int(want[1][:p].sum() > 2)
        if e < 2:
            assert not want[0].any(), "envs 0-1 should have no pair near"
    assert piled >= 3, "the piled-up envs should need several passes"
