"""merge-v0 / merge-v1: lock-step with highway-env, the seeded reset, multi-agent, config."""

import helpers as H
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhighway
from parity.lockstep import run_episode


@pytest.mark.parametrize(
    ("env_id", "policy", "seeds"),
    [("merge-v0", "random", range(2)), ("merge-v1", "lanes", range(1))],
)
def test_lockstep_with_highway_env(x64, env_id, policy, seeds):
    for seed in seeds:
        r = run_episode(env_id, {}, seed, policy)
        assert r.first_divergence is None, (seed, r.mismatches)
        assert r.first_over_tolerance is None, (seed, r.mismatches)
        assert r.terminated_step is not None  # the episode ends by a crash or x > 370


def test_reset_from_highway_seed_is_highway_envs_reset(x64):
    import gymnasium as gym
    import highway_env  # noqa: F401

    for seed in range(5):
        H.seeded_reset_against_highway_env(gym.make("merge-v0"), seed, atol=0.0, obs_atol=0.0)


def test_multi_agent_merge_in_users_jit():
    env, params = jaxhighway.make("merge-v0", jaxhighway.multi_agent_config(3, None))
    assert env.num_agents == 3 and env.observation_shape == (3, 5, 5)

    @jax.jit
    def rollout(key):
        keys = jax.random.split(key, 4)
        obs, state = jax.vmap(env.reset, (0, None))(keys, params)

        def step(carry, k):
            state = carry
            actions = jax.random.randint(k, (4, 3), 0, 5)
            obs, state, reward, term, trunc, info = jax.vmap(env.step, (0, 0, 0, None))(
                jax.random.split(k, 4), state, actions, params
            )
            return state, (obs, reward, term, info["done"], state.vehicles.position)

        return jax.lax.scan(step, state, jax.random.split(key, 25))[1]

    obs, reward, term, done, position = rollout(jax.random.key(0))
    assert obs.shape == (25, 4, 3, 5, 5) and reward.shape == (25, 4, 3)
    assert np.all(np.isfinite(np.asarray(reward))) and np.all(np.isfinite(np.asarray(obs)))
    assert bool(jnp.any(done))  # episodes end (x > 370 or a crash) and auto-reset
    # The agents start at their own spots: 30 m on lanes 1 and 0, 50 m on lane 1.
    _, state = env.reset(jax.random.key(1), params)
    np.testing.assert_array_equal(np.asarray(state.vehicles.position[:3]),
                                  [[30, 4], [30, 0], [50, 4]])  # fmt: skip
    assert state.vehicles.position.shape == (3 + 4, 2)  # three traffic cars and the merger


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({"controlled_vehicles": 5}, "controlled_vehicles"),
        ({"lanes_count": 3}, "unknown config key"),
        ({"merging_speed_reward": "x"}, "merging_speed_reward"),
        (
            {
                "collision_reward": 1,
                "merging_speed_reward": 0,
                "high_speed_reward": 1,
                "right_lane_reward": 0,
            },
            "collision_reward",
        ),
    ],
)
def test_bad_merge_config(config, message):
    with pytest.raises(ValueError, match=message):
        jaxhighway.make("merge-v0", config)


def test_unknown_id_lists_the_known_ones():
    with pytest.raises(ValueError, match="merge-v0"):
        jaxhighway.make("merge-v9")


def test_no_time_limit_has_a_step_cap():
    env, params = jaxhighway.make("merge-v0")
    assert np.isinf(float(params.duration))
    assert int(params.max_steps_in_episode) == params.episode_step_cap == 200
    assert env.episode_step_bound(params) == 200
    capped = params.replace(max_steps_in_episode=15)  # gymnax's way to set a time limit
    assert int(capped.max_steps_in_episode) == 15 and env.episode_step_bound(capped) == 15
