"""two-way-v0 and u-turn-v0/v1: the roads, lock-step with highway-env (TimeToCollision
along routes, the registered 15-step limit), the seeded reset, multi-agent in the user's
jit, config errors."""

import helpers as H
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import slow_except

import jaxhighway
from jaxhighway.scenarios import two_way, u_turn
from parity.lockstep import run_episode


def _highway_env(env_id, config=None):
    import gymnasium as gym
    import highway_env  # noqa: F401

    return gym.make(env_id, config=config or {})


@pytest.mark.parametrize(("env_id", "module"), [("two-way-v0", two_way), ("u-turn-v0", u_turn)])
def test_road_is_highway_envs(env_id, module):
    hw = _highway_env(env_id).unwrapped
    hw.reset(seed=0)
    net = module.make_road()
    names = [(f, t, i) for f, tos in hw.road.network.graph.items() for t, lanes in tos.items()
             for i in range(len(lanes))]  # fmt: skip
    assert list(net.spec().names) == names
    rng = np.random.default_rng(0)
    for (f, t, i), (_, ours) in zip(names, net.lanes(), strict=True):
        theirs = hw.road.network.get_lane((f, t, i))
        assert ours.length == theirs.length and ours.speed_limit == theirs.speed_limit
        for s, r in rng.uniform([-5, -3], [ours.length + 5, 3], (5, 2)):
            np.testing.assert_array_equal(ours.position(s, r), theirs.position(s, r))
            assert ours.heading_at(s) == theirs.heading_at(s)


@pytest.mark.parametrize(
    ("env_id", "config", "policy", "seed"),
    slow_except(
        [
            # two-way: the random ego crashes within a few steps; the lanes script weaves
            # into the oncoming lane; both run on to the registered 15-step limit.
            ("two-way-v0", {}, "lanes", 0),
            ("u-turn-v0", {}, "random", 1),
            ("u-turn-v1", {}, "lanes", 2),
            ("two-way-v0", {"observation": {"type": "Kinematics"}}, "random", 3),
            ("u-turn-v0", {"observation": {"type": "Kinematics"}}, "lanes", 4),
        ],
        {1},
    ),
)
def test_lockstep_with_highway_env(x64, env_id, config, policy, seed):
    r = run_episode(env_id, config, seed, policy, until_truncated=True)
    assert r.first_divergence is None, r.mismatches
    assert r.first_over_tolerance is None, r.mismatches
    assert r.max_errors["obs"] == 0.0
    assert r.truncated_step is not None  # the time limit ended it, in both


@pytest.mark.parametrize("env_id", ["u-turn-v0", "two-way-v0"])
def test_reset_from_highway_seed_is_highway_envs_reset(x64, env_id):
    for seed in range(3):
        H.seeded_reset_against_highway_env(_highway_env(env_id), seed)


def test_two_way_truncates_after_15_steps():
    """The registered TimeLimit: truncated at the 15th step (not before), crashed or not
    (`step_env`: no auto-reset); auto-reset then starts a new episode."""
    env, params = jaxhighway.make("two-way-v0")
    assert env.episode_step_bound(params) == 15 and int(params.max_steps_in_episode) == 15
    obs, state = env.reset(jax.random.key(0), params)

    @jax.jit
    def rollout(state):
        def step(state, k):
            obs, state, reward, term, trunc, info = env.step_env(k, state, 4, params)  # SLOWER
            return state, (reward, term, trunc)

        return jax.lax.scan(step, state, jax.random.split(jax.random.key(1), 16))

    state, (reward, term, trunc) = rollout(state)
    trunc = np.asarray(trunc)
    assert trunc[14] and not trunc[:14].any()
    # SLOWER from 30 m/s: speed index 1 then 0 of [20, 25, 30], on the right lane (id 1).
    np.testing.assert_allclose(np.asarray(reward[:3]), [0.4, 0.0, 0.0], atol=1e-6)
    _, restarted, *_ = jax.jit(env.step)(jax.random.key(2), state, 1, params)
    assert int(restarted.steps) == 0  # the 16 steps are past the limit: a new episode


@pytest.mark.parametrize("env_id", ["two-way-v0", "u-turn-v0"])
def test_multi_agent_spawn(env_id):
    env, params = jaxhighway.make(env_id, jaxhighway.multi_agent_config(2, None, env_id))
    assert env.num_agents == 2
    _, state = env.reset(jax.random.key(1), params)
    agents = np.asarray(state.vehicles.position[:2])
    if env_id == "two-way-v0":
        np.testing.assert_allclose(agents, [(30, 4), (10, 4)])
    else:
        np.testing.assert_allclose(agents, [(0, 44), (0, 48)])
        assert (np.asarray(state.vehicles.route.roads[:2]) >= 0).sum() == 6  # a -> b -> c -> d


@pytest.mark.slow  # the default suite's time budget: merge's multi-agent jit test runs
@pytest.mark.parametrize("env_id", ["two-way-v0", "u-turn-v0"])
def test_multi_agent_in_users_jit(env_id):
    env, params = jaxhighway.make(env_id, jaxhighway.multi_agent_config(2, None, env_id))

    @jax.jit
    def rollout(key):
        keys = jax.random.split(key, 8)
        obs, state = jax.vmap(env.reset, (0, None))(keys, params)

        def step(state, k):
            actions = jax.random.randint(k, (8, 2), 0, 5)
            obs, state, reward, term, trunc, info = jax.vmap(env.step, (0, 0, 0, None))(
                jax.random.split(k, 8), state, actions, params
            )
            return state, (obs, reward, info["done"])

        return jax.lax.scan(step, state, jax.random.split(key, 16))[1]

    obs, reward, done = rollout(jax.random.key(0))
    assert obs.shape == (16, 8, *env.observation_shape) and reward.shape == (16, 8, 2)
    assert np.isfinite(np.asarray(reward)).all() and np.isfinite(np.asarray(obs)).all()
    assert bool(jnp.any(done))


@pytest.mark.parametrize(
    ("env_id", "config", "message"),
    [
        ("two-way-v0", {"controlled_vehicles": 3}, "controlled_vehicles"),
        ("two-way-v0", {"max_episode_steps": 0}, "max_episode_steps"),
        ("two-way-v0", {"duration": 10}, "unknown config key"),
        ("u-turn-v0", {"controlled_vehicles": 0}, "controlled_vehicles"),
        ("u-turn-v0", {"duration": -1}, "duration"),
        ("u-turn-v0", {"reward_speed_range": [8, 8]}, "reward_speed_range"),
        ("u-turn-v0", {"collision_reward": 0.5}, "collision_reward"),
        ("u-turn-v1", {"lanes_count": 3}, "unknown config key"),
    ],
)
def test_bad_config(env_id, config, message):
    with pytest.raises(ValueError, match=message):
        jaxhighway.make(env_id, config)
