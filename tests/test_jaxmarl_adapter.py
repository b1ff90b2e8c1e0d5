"""JaxMARL adapter: JaxMARL's baseline loops and wrappers run on `JaxMARLHighway` unchanged.

- an IPPO-FF training loop shaped as JaxMARL's `baselines/IPPO/ippo_ff_mpe.py` (written
  here, not copied) runs two updates inside `jax.jit(make_train(config))`;
- a MAPPO-shaped rollout through a world-state wrapper built as JaxMARL's MAPPO MPE script
  builds it (`MPEWorldStateWrapper`);
- `CTRolloutManager` (JaxMARL's Q-learning baselines) constructed on the adapter and stepped;
- the spaces are jaxmarl's; the adapter equals `HighwayEnv.step_auto_reset` under
  jit/vmap/scan; and the module works with jaxmarl hidden.

Small scenes (3 controlled among 5) and 6-step episodes: fast compiles, resets in rollouts.
"""

import subprocess
import sys
from functools import partial
from typing import NamedTuple

import distrax
import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from flax.training.train_state import TrainState

import jaxhighway
from jaxhighway.adapters.jaxmarl import HAS_JAXMARL, JaxMARLHighway

FAST = "highway-fast-v0"
MULTI = {**jaxhighway.multi_agent_config(3, 5), "duration": 6}
K, V, F = 3, 5, 5  # agents, observed vehicles, features

needs_jaxmarl = pytest.mark.skipif(not HAS_JAXMARL, reason="needs jaxmarl (test extra)")


@pytest.fixture(scope="module")
def env() -> JaxMARLHighway:
    return JaxMARLHighway(FAST, MULTI)


# =========================================================================== JaxMARL-style helpers
def batchify(x: dict, agent_list: list[str], num_actors: int) -> jax.Array:
    """{agent: (num_envs, ...)} -> (num_actors, -1), agent-major, as JaxMARL's scripts."""
    x = jnp.stack([x[a] for a in agent_list])
    return x.reshape((num_actors, -1))


def unbatchify(x: jax.Array, agent_list: list[str], num_envs: int, num_agents: int) -> dict:
    """(num_actors,) -> {agent: (num_envs, 1)}: actions reach the env with shape (1,)."""
    x = x.reshape((num_agents, num_envs, -1))
    return {a: x[i] for i, a in enumerate(agent_list)}


class ActorCritic(nn.Module):
    """Feed-forward actor and critic with 64-unit tanh layers (IPPO-FF's network)."""

    action_dim: int

    @nn.compact
    def __call__(self, x):
        a = nn.tanh(nn.Dense(64)(x))
        a = nn.tanh(nn.Dense(64)(a))
        pi = distrax.Categorical(logits=nn.Dense(self.action_dim)(a))
        c = nn.tanh(nn.Dense(64)(x))
        c = nn.tanh(nn.Dense(64)(c))
        return pi, jnp.squeeze(nn.Dense(1)(c), axis=-1)


class Transition(NamedTuple):
    done: jax.Array
    action: jax.Array
    value: jax.Array
    reward: jax.Array
    log_prob: jax.Array
    obs: jax.Array
    info: dict


def make_train(config: dict, make_env):
    """IPPO-FF in the structure of JaxMARL's `ippo_ff_mpe.py`: only `make_env` is ours."""
    from jaxmarl.wrappers.baselines import MPELogWrapper

    env = make_env()
    config["NUM_ACTORS"] = env.num_agents * config["NUM_ENVS"]
    config["NUM_UPDATES"] = config["TOTAL_TIMESTEPS"] // config["NUM_STEPS"] // config["NUM_ENVS"]
    config["MINIBATCH_SIZE"] = (
        config["NUM_ACTORS"] * config["NUM_STEPS"] // config["NUM_MINIBATCHES"]
    )
    env = MPELogWrapper(env)

    def train(rng):
        network = ActorCritic(env.action_space(env.agents[0]).n)
        rng, _rng = jax.random.split(rng)
        init_x = jnp.zeros(env.observation_space(env.agents[0]).shape)
        params = network.init(_rng, init_x)
        lr = config["LR"]
        if config["ANNEAL_LR"]:  # linear decay over all minibatch steps, as JaxMARL's
            steps = config["NUM_UPDATES"] * config["UPDATE_EPOCHS"] * config["NUM_MINIBATCHES"]
            lr = optax.linear_schedule(config["LR"], 0.0, steps)
        tx = optax.chain(
            optax.clip_by_global_norm(config["MAX_GRAD_NORM"]), optax.adam(lr, eps=1e-5)
        )
        train_state = TrainState.create(apply_fn=network.apply, params=params, tx=tx)
        rng, _rng = jax.random.split(rng)
        obsv, env_state = jax.vmap(env.reset)(jax.random.split(_rng, config["NUM_ENVS"]))

        def _update_step(runner_state, unused):
            def _env_step(runner_state, unused):
                train_state, env_state, last_obs, rng = runner_state
                obs_batch = batchify(last_obs, env.agents, config["NUM_ACTORS"])
                rng, _rng = jax.random.split(rng)
                pi, value = network.apply(train_state.params, obs_batch)
                action = pi.sample(seed=_rng)
                log_prob = pi.log_prob(action)
                env_act = unbatchify(action, env.agents, config["NUM_ENVS"], env.num_agents)
                rng, _rng = jax.random.split(rng)
                rng_step = jax.random.split(_rng, config["NUM_ENVS"])
                obsv, env_state, reward, done, info = jax.vmap(env.step)(
                    rng_step, env_state, env_act
                )
                # The line of the issue: every info leaf must be one value per actor.
                info = jax.tree.map(lambda x: x.reshape(config["NUM_ACTORS"]), info)
                transition = Transition(
                    batchify(done, env.agents, config["NUM_ACTORS"]).squeeze(),
                    action,
                    value,
                    batchify(reward, env.agents, config["NUM_ACTORS"]).squeeze(),
                    log_prob,
                    obs_batch,
                    info,
                )
                return (train_state, env_state, obsv, rng), transition

            runner_state, traj_batch = jax.lax.scan(
                _env_step, runner_state, None, config["NUM_STEPS"]
            )
            train_state, env_state, last_obs, rng = runner_state
            _, last_val = network.apply(
                train_state.params, batchify(last_obs, env.agents, config["NUM_ACTORS"])
            )

            def _gae(carry, t):
                gae, next_value = carry
                delta = t.reward + config["GAMMA"] * next_value * (1 - t.done) - t.value
                gae = delta + config["GAMMA"] * config["GAE_LAMBDA"] * (1 - t.done) * gae
                return (gae, t.value), gae

            _, advantages = jax.lax.scan(
                _gae, (jnp.zeros_like(last_val), last_val), traj_batch, reverse=True
            )
            targets = advantages + traj_batch.value

            def _update_epoch(update_state, unused):
                def _update_minibatch(train_state, batch):
                    traj, gae, target = batch

                    def _loss(params):
                        pi, value = network.apply(params, traj.obs)
                        ratio = jnp.exp(pi.log_prob(traj.action) - traj.log_prob)
                        gae_n = (gae - gae.mean()) / (gae.std() + 1e-8)
                        clipped = jnp.clip(ratio, 1 - config["CLIP_EPS"], 1 + config["CLIP_EPS"])
                        actor = -jnp.minimum(ratio * gae_n, clipped * gae_n).mean()
                        critic = 0.5 * jnp.square(value - target).mean()
                        entropy = pi.entropy().mean()
                        return actor + config["VF_COEF"] * critic - config["ENT_COEF"] * entropy

                    loss, grads = jax.value_and_grad(_loss)(train_state.params)
                    return train_state.apply_gradients(grads=grads), loss

                train_state, traj_batch, advantages, targets, rng = update_state
                rng, _rng = jax.random.split(rng)
                batch_size = config["MINIBATCH_SIZE"] * config["NUM_MINIBATCHES"]
                perm = jax.random.permutation(_rng, batch_size)
                batch = jax.tree.map(
                    lambda x: x.reshape((batch_size, *x.shape[2:])),
                    (traj_batch, advantages, targets),
                )
                minibatches = jax.tree.map(
                    lambda x: jnp.take(x, perm, axis=0).reshape(
                        (config["NUM_MINIBATCHES"], -1, *x.shape[1:])
                    ),
                    batch,
                )
                train_state, losses = jax.lax.scan(_update_minibatch, train_state, minibatches)
                return (train_state, traj_batch, advantages, targets, rng), losses

            update_state = (train_state, traj_batch, advantages, targets, rng)
            update_state, losses = jax.lax.scan(
                _update_epoch, update_state, None, config["UPDATE_EPOCHS"]
            )
            train_state, rng = update_state[0], update_state[-1]
            metric = {**traj_batch.info, "loss": losses}
            return (train_state, env_state, last_obs, rng), metric

        rng, _rng = jax.random.split(rng)
        runner_state = (train_state, env_state, obsv, _rng)
        runner_state, metric = jax.lax.scan(_update_step, runner_state, None, config["NUM_UPDATES"])
        return {"runner_state": runner_state, "metrics": metric, "init_params": params}

    return train


IPPO_CONFIG = {
    "LR": 2.5e-4,
    "ANNEAL_LR": True,
    "MAX_GRAD_NORM": 0.5,
    "NUM_ENVS": 2,
    "NUM_STEPS": 8,
    "TOTAL_TIMESTEPS": 32,  # two updates
    "UPDATE_EPOCHS": 2,
    "NUM_MINIBATCHES": 2,
    "GAMMA": 0.99,
    "GAE_LAMBDA": 0.95,
    "CLIP_EPS": 0.2,
    "ENT_COEF": 0.01,
    "VF_COEF": 0.5,
}


# =========================================================================== tests
@needs_jaxmarl
def test_ippo_ff_loop_of_jaxmarl_runs_in_jit(env):
    config = dict(IPPO_CONFIG)
    out = jax.jit(make_train(config, lambda: env))(jax.random.key(0))
    metrics = out["metrics"]
    n_actors = config["NUM_ACTORS"]
    assert n_actors == 2 * K and config["NUM_UPDATES"] == 2
    for name in ("returned_episode_returns", "returned_episode", "speed", "done"):
        assert metrics[name].shape == (2, 8, n_actors), name
    assert metrics["rewards"]["collision_reward"].shape == (2, 8, n_actors)
    assert "final_observation" not in metrics
    assert bool(metrics["returned_episode"].any())  # 6-step episodes within 16 steps
    assert np.isfinite(np.asarray(metrics["loss"])).all()
    assert np.isfinite(np.asarray(metrics["returned_episode_returns"])).all()
    before = jax.tree.leaves(out["init_params"])
    after = jax.tree.leaves(out["runner_state"][0].params)
    assert any(not np.array_equal(a, b) for a, b in zip(before, after, strict=True))


@needs_jaxmarl
@pytest.mark.slow  # the default suite's time budget: the IPPO loop of JaxMARL runs
def test_mappo_rollout_with_world_state_wrapper(env):
    from jaxmarl.wrappers.baselines import JaxMARLWrapper, LogWrapper

    class WorldStateWrapper(JaxMARLWrapper):
        """As MAPPO's `MPEWorldStateWrapper`: obs["world_state"] = all agents' flat obs,
        concatenated, one row per agent."""

        @partial(jax.jit, static_argnums=0)
        def reset(self, key):
            obs, env_state = self._env.reset(key)
            obs["world_state"] = self.world_state(obs)
            return obs, env_state

        @partial(jax.jit, static_argnums=0)
        def step(self, key, state, action):
            obs, env_state, reward, done, info = self._env.step(key, state, action)
            obs["world_state"] = self.world_state(obs)
            return obs, env_state, reward, done, info

        def world_state(self, obs):
            all_obs = jnp.array([obs[a] for a in self._env.agents]).flatten()
            return jnp.expand_dims(all_obs, axis=0).repeat(self._env.num_agents, 0)

        def world_state_size(self):
            return sum(self._env.observation_space(a).shape[-1] for a in self._env.agents)

    wrapped = LogWrapper(WorldStateWrapper(env))
    assert wrapped.world_state_size() == env.world_state_size() == K * V * F
    num_envs, num_steps = 2, 8
    num_actors = num_envs * env.num_agents
    actor = ActorCritic(env.action_space(env.agents[0]).n)
    critic = nn.Dense(1)

    def rollout(key):
        k_a, k_c, k_r, key = jax.random.split(key, 4)
        actor_params = actor.init(k_a, jnp.zeros(env.observation_space(env.agents[0]).shape))
        critic_params = critic.init(k_c, jnp.zeros((wrapped.world_state_size(),)))
        obs, state = jax.vmap(wrapped.reset)(jax.random.split(k_r, num_envs))

        def body(carry, key):
            obs, state = carry
            k_act, k_step = jax.random.split(key)
            obs_batch = batchify(obs, env.agents, num_actors)
            world_state = obs["world_state"].swapaxes(0, 1).reshape((num_actors, -1))
            value = critic.apply(critic_params, world_state).squeeze(-1)
            pi, _ = actor.apply(actor_params, obs_batch)
            action = pi.sample(seed=k_act)
            env_act = unbatchify(action, env.agents, num_envs, env.num_agents)
            obs, state, reward, done, info = jax.vmap(wrapped.step)(
                jax.random.split(k_step, num_envs), state, env_act
            )
            info = jax.tree.map(lambda x: x.reshape(num_actors), info)
            done_batch = batchify(done, env.agents, num_actors).squeeze()
            # The adapter's own world state, of the post-step states, for comparison.
            ws_env = jax.vmap(env.get_world_state)(state.env_state)
            out = (world_state, value, done_batch, info, obs["world_state"], ws_env)
            return (obs, state), out

        _, out = jax.lax.scan(body, (obs, state), jax.random.split(key, num_steps))
        return out

    world_state, value, done, info, ws_wrapper, ws_env = jax.jit(rollout)(jax.random.key(1))
    assert world_state.shape == (num_steps, num_actors, K * V * F)
    assert value.shape == done.shape == (num_steps, num_actors)
    assert info["returned_episode_returns"].shape == (num_steps, num_actors)
    assert bool(info["returned_episode"].any())
    # After an auto-reset the wrapper's obs are the new episode's, as the env's state.
    np.testing.assert_array_equal(ws_wrapper, ws_env)


@needs_jaxmarl
def test_ct_rollout_manager_batch_reset_and_step(env):
    from jaxmarl.wrappers.baselines import CTRolloutManager, LogWrapper

    batch = 2
    wrapped = CTRolloutManager(LogWrapper(env), batch_size=batch)
    assert wrapped.obs_size == V * F + K  # flat obs plus the one-hot agent id
    assert wrapped.max_action_space == 5

    def rollout(key):
        k_r, key = jax.random.split(key)
        obs, state = wrapped.batch_reset(k_r)

        def body(carry, key):
            obs, state = carry
            k_act, k_step = jax.random.split(key)
            valid = wrapped.get_valid_actions(state.env_state)
            keys = jax.random.split(k_act, env.num_agents)
            actions = {a: wrapped.batch_sample(k, a) for a, k in zip(env.agents, keys, strict=True)}
            obs, state, reward, done, info = wrapped.batch_step(k_step, state, actions)
            return (obs, state), (obs, reward, done, valid)

        return jax.lax.scan(body, (obs, state), jax.random.split(key, 8))[1]

    obs, reward, done, valid = jax.jit(rollout)(jax.random.key(2))
    assert obs["agent_1"].shape == (8, batch, V * F + K)
    assert obs["__all__"].shape == (8, batch, K * V * F)  # default global state: concat obs
    assert reward["__all__"].shape == (8, batch)
    np.testing.assert_allclose(reward["__all__"], sum(reward[a] for a in env.agents), rtol=1e-6)
    assert bool(done["__all__"].any())
    assert valid["agent_0"].shape == (8, batch, 5) and bool((valid["agent_0"] == 1).all())
    # The one-hot agent id is the tail of every agent's obs (zeroed for done agents).
    alive = ~np.asarray(done["agent_2"])
    assert (np.asarray(obs["agent_2"])[alive][:, -K:] == [0, 0, 1]).all()


@needs_jaxmarl
def test_spaces_and_metadata_are_jaxmarl_s(env):
    from jaxmarl.environments.multi_agent_env import MultiAgentEnv
    from jaxmarl.environments.spaces import Box, Discrete
    from jaxmarl.wrappers.baselines import get_space_dim

    assert isinstance(env, MultiAgentEnv)
    assert env.agents == ["agent_0", "agent_1", "agent_2"] and env.num_agents == K
    for a in env.agents:
        assert isinstance(env.observation_space(a), Box)
        assert isinstance(env.action_space(a), Discrete)
        assert env.observation_space(a).shape == (V * F,)
        assert get_space_dim(env.observation_space(a)) == V * F
        assert get_space_dim(env.action_space(a)) == 5
    assert env.name == FAST and env.agent_classes == {"agents": env.agents}
    obs, state = env.reset(jax.random.key(0))
    assert all(obs[a].shape == (V * F,) and obs[a].dtype == jnp.float32 for a in env.agents)
    np.testing.assert_array_equal(  # jitted: eager op-by-op dispatch is slower here
        jnp.stack(list(jax.jit(env.get_obs)(state).values())), jnp.stack(list(obs.values()))
    )
    avail = env.get_avail_actions(state)
    assert all(avail[a].shape == (5,) and bool(avail[a].all()) for a in env.agents)
    states = jax.tree.map(lambda x: jnp.stack([x, x]), state)  # as SMAX scripts call it
    assert jax.eval_shape(jax.vmap(env.get_avail_actions), states)["agent_1"].shape == (2, 5)
    world = jax.eval_shape(env.get_world_state, state)  # values: the MAPPO test
    assert world.shape == (K, env.world_state_size())
    # (V, F) kept on request.
    nested = JaxMARLHighway(FAST, MULTI, flatten_obs=False)
    obs, _ = jax.eval_shape(nested.reset, jax.random.key(0))
    assert nested.observation_space("agent_0").shape == obs["agent_0"].shape == (V, F)


def test_scan_jit_vmap_equals_step_auto_reset():
    """The adapter under jit(vmap(scan)) with () and (1,) actions, against the env's own
    auto-resetting step for the same keys (also the checks of the former scan test)."""
    env = JaxMARLHighway(FAST, MULTI, final_observation=True)
    base, params = env.env, env.params

    def rollout(key):
        obs, state = env.reset(key)
        obs_ref, state_ref = base.reset_env(key, params)

        def body(carry, key):
            state, state_ref = carry
            k_act, k_step = jax.random.split(key)
            action = jax.random.randint(k_act, (K,), 0, 5)
            # agent_0 gets shape (1,) (JaxMARL's unbatchify), the others ().
            acts = {a: action[i] if i else action[i][None] for i, a in enumerate(env.agents)}
            obs, state, rewards, dones, infos = env.step(k_step, state, acts)
            ref = base.step_auto_reset(k_step, state_ref, action, params)
            return (state, ref[1]), (obs, rewards, dones, infos, ref)

        (state, state_ref), out = jax.lax.scan(body, (state, state_ref), jax.random.split(key, 10))
        return (obs, obs_ref, state, state_ref), out

    fn = jax.jit(jax.vmap(rollout), compiler_options=jaxhighway.compiler_options())
    first, (obs, rewards, dones, infos, ref) = fn(jax.random.split(jax.random.key(0), 2))
    obs0, obs0_ref, state, state_ref = first
    obs_ref, _, reward_ref, term_ref, trunc_ref, info_ref = ref
    stack = lambda d: jnp.stack([d[a] for a in env.agents], axis=-2)  # noqa: E731
    np.testing.assert_array_equal(stack(obs0), obs0_ref.reshape(2, K, V * F))
    np.testing.assert_array_equal(stack(obs), obs_ref.reshape(2, 10, K, V * F))
    for got, want in zip(jax.tree.leaves(state), jax.tree.leaves(state_ref), strict=True):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(jnp.stack([rewards[a] for a in env.agents], -1), reward_ref)
    np.testing.assert_array_equal(
        jnp.stack([dones[a] for a in env.agents], -1), term_ref | trunc_ref
    )
    np.testing.assert_array_equal(dones["__all__"], info_ref["done"])
    np.testing.assert_array_equal(
        infos.pop("final_observation"), info_ref["final_observation"].reshape(2, 10, K, -1)
    )
    # The former scan test: keys, shapes, resets, and an episode's end ends every agent.
    assert set(dones) == {"agent_0", "agent_1", "agent_2", "__all__"}
    assert rewards["agent_1"].shape == (2, 10) and dones["__all__"].shape == (2, 10)
    assert bool(dones["__all__"].any(axis=1).all())  # duration 6: each rollout reset
    for leaf in jax.tree.leaves(infos):
        assert leaf.shape == (2, 10, K)  # one value per agent
    assert np.isfinite(np.asarray(rewards["agent_2"])).all()
    d = np.asarray(dones["__all__"])
    for a in env.agents:
        assert np.asarray(dones[a])[d].all()


@pytest.mark.slow  # moved out of the default suite (its time budget); run with -m slow
def test_works_without_jaxmarl():
    code = """
import sys
sys.modules["jaxmarl"] = None  # import jaxmarl -> ImportError
import jax, jax.numpy as jnp, jaxhighway
from jaxhighway.adapters import spaces
from jaxhighway.adapters.jaxmarl import HAS_JAXMARL, JaxMARLHighway
assert not HAS_JAXMARL
config = {**jaxhighway.multi_agent_config(2, 3), "duration": 2}
env = JaxMARLHighway("highway-fast-v0", config)
assert isinstance(env.observation_space("agent_0"), spaces.Box)
assert isinstance(env.action_space("agent_1"), spaces.Discrete)
assert env.observation_space("agent_0").shape == (25,) and env.name == "highway-fast-v0"
obs, state = env.reset(jax.random.key(0))
acts = {a: jnp.array([3]) for a in env.agents}
for i in range(2):
    obs, state, rewards, dones, infos = env.step(jax.random.key(i), state, acts)
assert bool(dones["__all__"]) and obs["agent_1"].shape == (25,)
# The stand-in step auto-resets as jaxmarl's: reset of the second half of the split key.
obs_re, _ = env.env.reset_env(jax.random.split(jax.random.key(1))[1], env.params)
assert bool((jnp.stack([obs[a] for a in env.agents]) == obs_re.reshape(2, 25)).all())
assert all(x.shape == (2,) for x in jax.tree.leaves(infos))
assert env.get_world_state(state).shape == (2, env.world_state_size())
assert "jaxmarl" not in [m.split(".")[0] for m in sys.modules if sys.modules[m] is not None]
"""
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
