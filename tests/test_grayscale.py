"""GrayscaleObservation: the frame stack in the state (reset, step, auto-reset, in the
user's jit), frames against highway-env's on the same states, spaces, config errors."""

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import slow_except

import jaxhighway
from parity.grayscale_agreement import GRAYSCALE, compare_episode

CONFIG = {"observation": GRAYSCALE}


@pytest.fixture(scope="module")
def fast():
    env, params = jaxhighway.make("highway-fast-v0", CONFIG)
    return env, params


def test_stack_in_the_state_through_steps_and_auto_reset(fast):
    env, params = fast
    assert env.observation_shape == (4, 128, 64) and env.env_config.observation_dtype == np.uint8

    @jax.jit
    def rollout(key):
        obs, state = env.reset(key, params)

        def step(state, k):
            obs, state, reward, term, trunc, info = env.step(k, state, 3, params)  # FASTER
            return state, (obs, info["final_observation"], info["done"])

        return obs, jax.lax.scan(step, state, jax.random.split(key, 40))[1]

    first, (obs, final, done) = (jax.tree.map(np.asarray, x) for x in rollout(jax.random.key(0)))
    assert first.dtype == np.uint8 and (first[:3] == 0).all() and first[3].any()
    assert done.any()  # FASTER crashes into the traffic within 40 steps
    t = int(np.argmax(done))
    assert t >= 2
    # Each step pushes one frame: the previous newest is one slot older.
    np.testing.assert_array_equal(obs[0, 2], first[3])
    np.testing.assert_array_equal(obs[1, :3], obs[0, 1:])
    np.testing.assert_array_equal(final[t, :3], obs[t - 1, 1:])  # the ended episode's stack
    assert (obs[t, :3] == 0).all() and obs[t, 3].any()  # a new episode's stack
    # highway-env's gray levels (weights [0.2989, 0.5870, 0.1140]): outlines, road,
    # ego, its headlights, IDM vehicles, theirs, lane lines.
    assert set(np.unique(first[3])) <= {59, 99, 132, 146, 171, 176, 222, 254}


def test_multi_agent_views_and_adapter_space():
    config = {**jaxhighway.multi_agent_config(2, 5), "observation": {
        "type": "MultiAgentObservation", "observation_config": GRAYSCALE}}  # fmt: skip
    env, params = jaxhighway.make("highway-fast-v0", config)
    obs, state = jax.jit(env.reset)(jax.random.key(1), params)
    assert obs.shape == (2, 4, 128, 64) and state.frames.shape == (2, 4, 128, 64)
    assert not np.array_equal(np.asarray(obs[0, -1]), np.asarray(obs[1, -1]))  # two cameras
    from jaxhighway.adapters import JaxHighwayEnv

    space = JaxHighwayEnv("highway-fast-v0", CONFIG).observation_space
    assert space == gym.spaces.Box(0, 255, (4, 128, 64), np.uint8)


@pytest.mark.parametrize(
    "env_id", slow_except(["highway-fast-v0", "roundabout-v0", "u-turn-v0"], {1})
)
def test_frames_are_highway_envs_x64(x64, env_id):
    """With x64 the frames of a random-action episode (turning vehicles included) are
    highway-env's, pixel for pixel."""
    r = compare_episode(env_id, 1, CONFIG, max_steps=12)
    assert r["frames"] > 3 and r["identical"] == r["frames"], r


@pytest.mark.parametrize(
    ("observation", "message"),
    [
        ({"type": "GrayscaleObservation"}, "observation_shape"),
        ({**GRAYSCALE, "observation_shape": [128]}, "observation_shape"),
        ({**GRAYSCALE, "observation_shape": [0, 64]}, "observation_shape"),
        ({**GRAYSCALE, "stack_size": 0}, "stack_size"),
        ({**GRAYSCALE, "weights": [0.3, 0.6]}, "weights"),
        ({**GRAYSCALE, "scaling": 0}, "scaling"),
        ({**GRAYSCALE, "centering_position": [0.5]}, "centering_position"),
        ({**GRAYSCALE, "stack": 4}, "stack"),
    ],
)
def test_bad_config(observation, message):
    with pytest.raises(ValueError, match=message):
        jaxhighway.make("highway-fast-v0", {"observation": observation})


def test_reset_from_highway_seed_starts_the_stack(x64):
    """`reset_from_highway_seed` on a GrayscaleObservation env: highway-env's reset
    state and its first observation (zeros and one frame), bit for bit."""
    hw = gym.make("u-turn-v0", config=CONFIG)
    obs_hw, _ = hw.reset(seed=4)
    env, params = jaxhighway.make("u-turn-v0", CONFIG)
    obs, state = jaxhighway.reset_from_highway_seed(env, params, 4)
    np.testing.assert_array_equal(np.asarray(obs), obs_hw)
    np.testing.assert_array_equal(np.asarray(state.frames), obs_hw)


def test_frames_are_pure_functions_of_the_state(fast):
    env, params = fast
    _, state = env.reset(jax.random.key(2), params)
    a = jax.jit(env.frame)(state, params)
    b = env.frame(jax.tree.map(jnp.copy, state), params)
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(np.asarray(a), np.asarray(state.frames[-1]))
