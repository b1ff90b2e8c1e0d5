"""Tests of the continuous-action PPO learners and algos/a2c.py: the Gaussian policy, A2C as
the one-epoch one-minibatch PPO update (checked against A2C's loss written out), training
inside jit/vmap, evaluation baselines, checkpoints, bad configs, and (slow) learning."""

import dataclasses

import chex
import distrax
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from helpers import PPO_TINY_SETUP

from algos import a2c, dqn, evaluation, ippo

TINY = a2c.Config(**{**PPO_TINY_SETUP, "update_epochs": 1, "num_minibatches": 1,
                     "num_steps": 4, "total_timesteps": 16})  # fmt: skip


def test_gaussian_draws_are_one_per_env_key_and_scaled():
    loc = jnp.arange(12.0).reshape(6, 2)  # 3 envs x 2 agents, 2 action numbers
    pi = distrax.MultivariateNormalDiag(loc, jnp.full((6, 2), 0.5))
    keys = jax.random.split(jax.random.key(0), 3)
    action = ippo.sample_actions(pi, keys, num_agents=2)
    assert action.shape == (6, 2)
    # Env 1's draw depends on its own key only: the same with env 0's key changed.
    other = ippo.sample_actions(pi, keys.at[0].set(jax.random.key(9)), num_agents=2)
    np.testing.assert_array_equal(action[2:], other[2:])
    assert not np.allclose(action[:2], other[:2])
    noise = jax.random.normal(keys[1], (2, 2))
    np.testing.assert_allclose(action[2:4], loc[2:4] + 0.5 * noise, rtol=1e-6)


@pytest.fixture(scope="module")
def tiny_fns():
    fns = a2c.make_train_fns(TINY)
    state = jax.jit(fns.init)(jax.random.key(0))
    return fns, state


def test_a2c_update_is_a2cs_loss_gradient_step(tiny_fns):
    """One update_step equals an RMSprop step on A2C's loss
    -mean(A log pi(a|s)) + vf_coef * 0.5 * mean((V - target)^2) - ent_coef * mean(H),
    with unnormalised n-step (lambda = 1) advantages, over the valid samples."""
    fns, state = tiny_fns
    (after, metrics), (_, traj) = jax.jit(lambda s: (fns.update_step(s), fns.rollout(s)))(state)

    @jax.jit  # one compilation, not one per eager op
    def expected_params(params, traj):
        adv, targets = ippo.compute_gae(traj.value, traj.next_value, traj.reward,
                                        traj.terminated, traj.cut, TINY.gamma,
                                        TINY.gae_lambda)  # fmt: skip
        mask = traj.valid.astype(jnp.float32)
        count = jnp.maximum(mask.sum(), 1.0)

        def a2c_loss(params):
            pi, value = fns.network.apply(params, traj.obs)
            mean = lambda x: jnp.sum(x * mask) / count  # noqa: E731
            policy = -mean(adv * pi.log_prob(traj.action))
            return (
                policy
                + TINY.vf_coef * 0.5 * mean(jnp.square(value - targets))
                - (TINY.ent_coef * mean(pi.entropy()))
            )

        grads = jax.grad(a2c_loss)(params)
        tx = ippo.optimizer(TINY, TINY.lr)
        updates, _ = tx.update(grads, tx.init(params), params)
        return optax.apply_updates(params, updates)

    expected = expected_params(state.train_state.params, traj)
    chex.assert_trees_all_close(after.train_state.params, expected, rtol=2e-5, atol=1e-7)
    # The ratio is exactly 1 at the only gradient step: nothing is clipped.
    assert float(metrics["approx_kl"]) == 0.0 and float(metrics["clip_frac"]) == 0.0
    assert traj.action.shape == (TINY.num_steps, TINY.num_envs * TINY.controlled_vehicles, 2)


@pytest.mark.slow  # the default suite's time budget (the A2C update test trains continuously)
def test_continuous_ppo_trains_inside_jit_and_vmap_deterministically():
    config = ippo.Config(**{**PPO_TINY_SETUP, "action": "ContinuousAction"})
    train = jax.jit(jax.vmap(ippo.make_train(config)))
    keys = jax.random.split(jax.random.key(0), 2)
    out = jax.block_until_ready(train(keys))
    for name, value in out["metrics"].items():
        assert np.all(np.isfinite(np.asarray(value))), name
    params = out["runner_state"].train_state.params["params"]
    assert params["log_std"].shape == (2, 2)  # seeds x (acceleration, steering)
    assert not np.allclose(params["log_std"][0], params["log_std"][1])  # seeds differ
    chex.assert_trees_all_equal(out["metrics"], jax.block_until_ready(train(keys))["metrics"])


def test_continuous_evaluation_baselines_and_checkpoint(tiny_fns, tmp_path):
    fns, state = tiny_fns
    act = evaluation.make_policy(TINY)
    obs = state.last_obs[0]  # (agents, vehicles, features)
    params = state.train_state.params
    key = jax.random.key(3)
    greedy, random, idle = (act(params, obs, key, p) for p in range(3))
    pi = fns.network.apply(params, obs, method=ippo.ActorCritic.policy)
    np.testing.assert_array_equal(greedy, pi.loc)  # the Gaussian's mean
    assert random.shape == (2, 2) and np.all(np.abs(random) <= 1.0)
    np.testing.assert_array_equal(idle, np.zeros((2, 2)))
    stacked = jax.tree.map(lambda x: x[None], params)
    config = dataclasses.replace(TINY, num_seeds=1)
    evaluation.save_checkpoint(tmp_path, config, stacked)
    loaded_config, loaded = evaluation.load_checkpoint(tmp_path)
    assert type(loaded_config) is a2c.Config and loaded_config == config
    chex.assert_trees_all_equal(jax.device_get(stacked), jax.device_get(loaded))


def test_bad_configs_fail_with_clear_errors():
    with pytest.raises(ValueError, match="update_epochs=4: A2C takes one gradient step"):
        a2c.Config(update_epochs=4)
    with pytest.raises(ValueError, match="num_minibatches=2"):
        a2c.Config(num_minibatches=2)
    with pytest.raises(ValueError, match="DQN needs a discrete action type"):
        dqn.make_train_fns(dqn.Config(action="ContinuousAction", num_envs=2, batch_size=2))


@pytest.mark.slow
def test_a2c_learns_to_drive_continuously():
    """A2C on ContinuousAction, one car among 4 on highway-fast-v0, 512k env steps: the
    greedy policy beats random commands in return and crashes far less than the zero
    command (which keeps its lane and speed into the car ahead: 59% crashes). Measured
    2026-12-18: return 11.3 with 0% crashes at 19.5 m/s, vs random commands 1.9 (off the
    road), zero command 16.9: at this budget it drives too slowly to beat the zero
    command's return."""
    config = a2c.Config(env_id="highway-fast-v0", controlled_vehicles=1, vehicles_count=4,
                        num_envs=256, total_timesteps=256 * 5 * 400)  # fmt: skip
    out = jax.jit(jax.vmap(a2c.make_train(config)))(jax.random.split(jax.random.key(0), 1))
    params = out["runner_state"].train_state.params
    results = evaluation.evaluate_policies(config, params, num_episodes=256, seed=1)
    greedy = results["greedy"]
    assert greedy["return"] > results["random"]["return"] + 3.0, results
    assert greedy["crash_rate"] < results["idle"]["crash_rate"] / 2, results
