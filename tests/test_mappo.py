"""Tests of algos/mappo.py: the global state, training inside jit/vmap, the centralised
critic's input, checkpoints, and (slow) learning."""

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import PPO_LEARNING_SETUP, PPO_TINY_SETUP

from algos import evaluation, ippo, mappo

TINY = mappo.Config(**PPO_TINY_SETUP)


def test_global_state_holds_every_agents_observation_and_its_id():
    obs = jax.random.normal(jax.random.key(0), (4, 3, 5, 5))  # envs, agents, vehicles, feats
    state = mappo.critic_input(obs)
    assert state.shape == (4, 3, 3 * 25 + 3)
    for e in range(4):
        for a in range(3):
            np.testing.assert_array_equal(state[e, a, :75], obs[e].reshape(-1))
            np.testing.assert_array_equal(state[e, a, 75:], np.eye(3)[a])


@pytest.fixture(scope="module")
def tiny_train():
    train = jax.jit(jax.vmap(mappo.make_train(TINY)))
    keys = jax.random.split(jax.random.key(0), 2)
    return train, keys, jax.block_until_ready(train(keys))


def test_train_is_finite_deterministic_and_centralised(tiny_train):
    train, keys, out = tiny_train
    for name, value in out["metrics"].items():
        assert value.shape == (2, 2), name
        assert np.all(np.isfinite(np.asarray(value))), name
    again = jax.block_until_ready(train(keys))
    chex.assert_trees_all_equal(out["metrics"], again["metrics"])
    params = out["runner_state"].train_state.params["params"]
    env, _ = mappo.make_env(TINY)
    obs_size = int(np.prod(env.observation_shape[1:]))
    # The critic reads both agents' observations and the agent id; the actor its own.
    assert params["critic"]["Dense_0"]["kernel"].shape[1] == 2 * obs_size + 2
    assert params["actor"]["Dense_0"]["kernel"].shape[1] == obs_size


def test_mappo_checkpoint_round_trips(tiny_train, tmp_path):
    _, _, out = tiny_train
    params = out["runner_state"].train_state.params
    config = dataclasses.replace(TINY, num_seeds=2)
    evaluation.save_checkpoint(tmp_path, config, params)
    loaded_config, loaded = evaluation.load_checkpoint(tmp_path)
    assert type(loaded_config) is mappo.Config and loaded_config == config
    chex.assert_trees_all_equal(jax.device_get(params), jax.device_get(loaded))
    assert evaluation.algo_of(config) is mappo
    assert evaluation.algo_of(dataclasses.replace(ippo.Config(), seed=1)) is ippo


def test_greedy_action_uses_the_actor_only(tiny_train):
    _, _, out = tiny_train
    params = jax.tree.map(lambda x: x[0], out["runner_state"].train_state.params)
    env, _ = mappo.make_env(TINY)
    network = mappo.make_network(TINY, env.num_actions)
    obs = jax.random.normal(jax.random.key(3), (7, *env.observation_shape[1:]))
    actions = mappo.greedy_action(network, params, obs)
    pi = network.apply(params, obs, method=ippo.ActorCritic.policy)
    np.testing.assert_array_equal(actions, jnp.argmax(pi.logits, -1))


@pytest.mark.slow
def test_mappo_learns_small_config():
    """The IPPO learning test's setup (2 agents among 4 IDM vehicles, 3 lanes, 256 envs x
    40 updates) with the centralised critic."""
    config = mappo.Config(**PPO_LEARNING_SETUP)
    out = jax.jit(jax.vmap(mappo.make_train(config)))(jax.random.split(jax.random.key(0), 1))
    params = out["runner_state"].train_state.params
    results = evaluation.evaluate_policies(config, params, num_episodes=256, seed=1)
    greedy, idle = results["greedy"], results["idle"]
    assert greedy["return"] > idle["return"] + 5.0, results
    assert greedy["crash_rate"] < 0.2, results
