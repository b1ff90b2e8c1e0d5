"""Tests of jaxhighway.with_observation: the user's observation in reset, step and
final_observation, unchanged dynamics, the user's own jit/vmap/scan, and bad input."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhighway

CONFIG = {"vehicles_count": 4, "duration": 3}


def speeds(state, params):
    return state.vehicles.speed


@pytest.fixture(scope="module")
def envs():
    base, params = jaxhighway.make("highway-fast-v0", CONFIG)
    return base, jaxhighway.with_observation(base, params, speeds), params


def test_observation_is_the_function_and_dynamics_are_unchanged(envs):
    """In the user's jit(vmap(scan)): the wrapped env's states, rewards and episode ends
    are the configured env's; its observations are the function's, after auto-resets
    too, and final_observation is the function of the pre-reset state."""
    base, env, params = envs
    assert env.observation_shape == (5,) and env.observation_dtype == jnp.float32
    assert env.episode_step_bound(params) == 3  # the wrapped env's API passes through

    def run(e, key):
        def body(carry, k):
            obs, state = carry
            obs, state, reward, terminated, truncated, info = e.step(k, state, 3, params)
            return (obs, state), (obs, reward, info["done"], info["final_observation"], state)

        first = e.reset(key, params)
        return first, jax.lax.scan(body, first, jax.random.split(key, 6))[1]

    keys = jax.random.split(jax.random.key(0), 2)
    both = jax.jit(jax.vmap(lambda k: (run(env, k), run(base, k))))
    ((obs0, state0), (obs, reward, done, final, states)), base_run = both(keys)
    (_, base_state0), (_, base_reward, base_done, _, base_states) = base_run
    chex.assert_trees_all_equal((state0, states), (base_state0, base_states))
    np.testing.assert_array_equal(reward, base_reward)
    np.testing.assert_array_equal(done, base_done)
    assert bool(done.any())  # 3 s at 1 Hz: the auto-reset happened
    np.testing.assert_array_equal(obs0, state0.vehicles.speed)
    np.testing.assert_array_equal(obs, states.vehicles.speed)  # after the resets too
    np.testing.assert_array_equal(final[~done], obs[~done])
    assert not np.array_equal(final[done], obs[done])


def test_bad_input_is_a_clear_error(envs):
    base, _, params = envs
    with pytest.raises(ValueError, match="must be a jaxhighway env"):
        jaxhighway.with_observation("highway-v0", params, speeds)
    with pytest.raises(ValueError, match="observe_fn must be a function"):
        jaxhighway.with_observation(base, params, 3)
    with pytest.raises(ValueError, match="must return one array"):
        jaxhighway.with_observation(base, params, lambda s, p: (s.time, s.steps))
