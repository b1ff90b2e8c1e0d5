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
