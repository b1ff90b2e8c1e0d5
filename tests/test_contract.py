"""gymnax's contract: `env.reset` / `env.step` are the functions research code calls, at top
level and inside its own `jit`, `vmap`, `lax.scan`, `lax.cond` (and `shard_map`, see
test_cpu.py), with the same results; a PureJaxRL-shaped training loop runs verbatim in
structure."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import jaxhighway

SMALL = {"vehicles_count": 8, "duration": 4}


@pytest.fixture(scope="module")
def fast():
    return jaxhighway.make("highway-fast-v0", SMALL)


def assert_trees_equal(got, want, what: str) -> None:
    for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        np.testing.assert_array_equal(np.asarray(g), np.asarray(w), err_msg=what)


def test_jit_vmap_reset_and_step_equal_top_level_calls(fast):
    """The issue's failing call (`jax.jit(jax.vmap(env.reset))`) and its step twin give,
    env by env, what top-level `env.reset` / `env.step` give."""
    env, params = fast
    n = 4
    keys = jax.random.split(jax.random.key(0), n)
    obs, states = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    actions = jnp.asarray([0, 1, 3, 4])
    out = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))(keys, states, actions, params)
    for i in range(n):
        o, s = env.reset(keys[i], params)
        state_i = jax.tree.map(lambda x, i=i: x[i], states)
        assert_trees_equal((obs[i], state_i), (o, s), f"reset {i}")
        want = env.step(keys[i], s, int(actions[i]), params)
        assert_trees_equal(jax.tree.map(lambda x, i=i: x[i], out), want, f"step {i}")


def test_step_inside_scan_and_cond_equals_top_level_loop(fast):
    """`env.step` in a jitted `lax.scan` (through episode ends and auto-resets) and under
    `lax.cond` matches a Python loop of top-level calls."""
    env, params = fast
    steps = 6  # duration 4 s at 1 Hz: one auto-reset inside the scan
    keys = jax.random.split(jax.random.key(3), steps)
    actions = jnp.asarray([3, 3, 0, 1, 2, 4])
    _, state0 = env.reset(jax.random.key(2), params)

    @jax.jit
    def rollout(state):
        def body(state, inputs):
            key, action = inputs
            obs, state, reward, terminated, truncated, info = jax.lax.cond(
                action >= 0,
                lambda s: env.step(key, s, action, params),
                lambda s: env.step(key, s, 1, params),
                state,
            )
            return state, (obs, reward, terminated, truncated, info["done"])

        return jax.lax.scan(body, state, (keys, actions))

    got = rollout(state0)
    state, outs = state0, []
    for key, action in zip(keys, actions, strict=True):
        obs, state, reward, terminated, truncated, info = env.step(key, state, action, params)
        outs.append((obs, reward, terminated, truncated, info["done"]))
    want = (state, jax.tree.map(lambda *x: jnp.stack(x), *outs))
    assert bool(np.asarray(got[1][4]).any()), "the rollout should cross an episode end"
    assert_trees_equal(got, want, "scan vs loop")


class ActorCritic(nn.Module):
    num_actions: int

    @nn.compact
    def __call__(self, obs):
        x = obs.reshape((*obs.shape[:-2], -1))
        x = nn.tanh(nn.Dense(32)(x))
        return nn.Dense(self.num_actions)(x), nn.Dense(1)(x)[..., 0]


def make_train(config: dict):
    """A PureJaxRL `ppo.py`-shaped trainer: env made outside, `env.reset`/`env.step`
    called inside the jitted `train`, envs vmapped, rollouts by `lax.scan`."""
    env, env_params = jaxhighway.make("highway-v0", config["ENV_CONFIG"])
    num_envs, num_steps = config["NUM_ENVS"], config["NUM_STEPS"]
    network = ActorCritic(env.num_actions)
    tx = optax.adam(config["LR"])

    def train(rng):
        rng, init_rng, reset_rng = jax.random.split(rng, 3)
        net_params = network.init(init_rng, jnp.zeros(env.observation_shape))
        opt_state = tx.init(net_params)
        obsv, env_state = jax.vmap(env.reset, in_axes=(0, None))(
            jax.random.split(reset_rng, num_envs), env_params
        )

        def update(runner, _):
            net_params, opt_state, env_state, last_obs, rng = runner

            def env_step(carry, _):
                env_state, last_obs, rng = carry
                rng, act_rng, step_rng = jax.random.split(rng, 3)
                logits, value = network.apply(net_params, last_obs)
                action = jax.random.categorical(act_rng, logits)
                log_prob = jax.nn.log_softmax(logits)[jnp.arange(num_envs), action]
                obsv, env_state, reward, terminated, truncated, info = jax.vmap(
                    env.step, in_axes=(0, 0, 0, None)
                )(jax.random.split(step_rng, num_envs), env_state, action, env_params)
                transition = (last_obs, action, log_prob, value, reward, terminated)
                return (env_state, obsv, rng), transition

            (env_state, last_obs, rng), traj = jax.lax.scan(
                env_step, (env_state, last_obs, rng), None, num_steps
            )
            obs, action, old_log_prob, value, reward, terminated = traj
            _, last_value = network.apply(net_params, last_obs)

            def gae(carry, t):
                advantage, next_value = carry
                r, v, done = t
                delta = r + 0.99 * next_value * (1 - done) - v
                advantage = delta + 0.99 * 0.95 * (1 - done) * advantage
                return (advantage, v), advantage

            _, advantages = jax.lax.scan(
                gae,
                (jnp.zeros_like(last_value), last_value),
                (reward, value, terminated.astype(jnp.float32)),
                reverse=True,
            )
            targets = advantages + value

            def loss_fn(p):
                logits, v = network.apply(p, obs)
                log_prob = jnp.take_along_axis(jax.nn.log_softmax(logits), action[..., None], -1)[
                    ..., 0
                ]
                ratio = jnp.exp(log_prob - old_log_prob)
                adv = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
                clipped = jnp.clip(ratio, 0.8, 1.2) * adv
                return -jnp.minimum(ratio * adv, clipped).mean() + 0.5 * ((v - targets) ** 2).mean()

            loss, grads = jax.value_and_grad(loss_fn)(net_params)
            updates, opt_state = tx.update(grads, opt_state)
            net_params = optax.apply_updates(net_params, updates)
            runner = (net_params, opt_state, env_state, last_obs, rng)
            return runner, (loss, reward.mean())

        runner = (net_params, opt_state, env_state, obsv, rng)
        runner, metrics = jax.lax.scan(update, runner, None, config["NUM_UPDATES"])
        return {"runner_state": runner, "metrics": metrics}

    return train


def test_purejaxrl_shaped_training_loop_runs_on_highway_v0():
    """`jax.jit(make_train(config))(rng)` with the env's own reset/step inside: finite
    losses and rewards, and the same result when run twice (deterministic)."""
    config = {
        "ENV_CONFIG": {"vehicles_count": 10, "duration": 6},
        "NUM_ENVS": 4,
        "NUM_STEPS": 8,
        "NUM_UPDATES": 2,
        "LR": 3e-4,
    }
    train = jax.jit(make_train(config))
    out = train(jax.random.key(0))
    loss, reward = (np.asarray(x) for x in out["metrics"])
    assert loss.shape == (2,) and np.isfinite(loss).all()
    assert np.isfinite(reward).all() and (reward >= 0).all() and (reward <= 1).all()
    again = train(jax.random.key(0))
    assert_trees_equal(again["metrics"], out["metrics"], "rerun")


def test_equal_configs_share_one_compiled_program(fast):
    """A second `make` of the same config (a notebook cell run again) reuses the first
    env's compiled reset and step; any config difference, one read only while tracing
    included, compiles its own."""
    from jaxhighway.env import _shared_jits
    from jaxhighway.utils import compiler_options

    env, params = fast
    top_reset, top_step, *_ = _shared_jits(tuple(sorted(compiler_options().items())))
    obs, state = env.reset(jax.random.key(0), params)
    env.step(jax.random.key(1), state, 1, params)
    sizes = top_reset._cache_size(), top_step._cache_size()
    again, params_again = jaxhighway.make("highway-fast-v0", dict(SMALL))
    assert again == env and again is not env
    obs2, state2 = again.reset(jax.random.key(0), params_again)
    again.step(jax.random.key(1), state2, 1, params_again)
    assert (top_reset._cache_size(), top_step._cache_size()) == sizes
    assert_trees_equal(obs2, obs, "reset of the second env")
    other, _ = jaxhighway.make("highway-fast-v0", {**SMALL, "randomize_behavior": False})
    assert other != env
