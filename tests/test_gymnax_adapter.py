"""gymnax adapters: real gymnax clients run unchanged.

- spaces are gymnax's own classes and the envs subclass gymnax's `Environment`;
- `env_params.max_steps_in_episode` is the step at which the env truncates;
- both step shapes (gymnax 1.x 6-tuple, 0.x 5-tuple) equal `env.step_auto_reset`;
- gymnax's own wrappers (`LogWrapper`, `FlattenObservationWrapper`, `StickyActionWrapper`,
  `LegacyStepAPIWrapper`) in a jitted `lax.scan` over vmapped envs;
- rejax 0.1.3's PPO and DQN train (a few steps) on the 0.x shape;
- without gymnax, the module imports and works with its duck-typed spaces.

Needs the gymnax extra (gymnax, rejax); small scenes and short episodes keep compiles fast.
"""

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhighway

gymnax = pytest.importorskip("gymnax")
rejax = pytest.importorskip("rejax")

from gymnax.environments.environment import Environment  # noqa: E402
from gymnax.environments.spaces import Box, Discrete, gymnax_space_to_gym_space  # noqa: E402
from gymnax.wrappers import (  # noqa: E402
    FlattenObservationWrapper,
    LegacyStepAPIWrapper,
    LogWrapper,
    StickyActionWrapper,
)

from jaxhighway.adapters.gymnax import GymnaxHighway, GymnaxLegacyHighway  # noqa: E402

FAST = "highway-fast-v0"
# Episodes of 3 s at 2 Hz: 6 steps, so a 10-step rollout crosses an auto-reset.
CONFIG = {"vehicles_count": 5, "duration": 3, "policy_frequency": 2}
MAX_STEPS = 6
NUM_ENVS, NUM_STEPS = 4, 10
# Compiling dominates these tiny runs; XLA's backend optimisation level 0 compiles them
# ~4x faster. A `jax.jit` option, so the clients' own code runs unchanged.
FAST_COMPILE = {"xla_backend_optimization_level": 0}


def _assert_trees_equal(a, b):
    jax.tree.map(np.testing.assert_array_equal, a, b)


def _episode_ends(done: np.ndarray, terminated: np.ndarray) -> list[tuple[int, bool]]:
    """(length, terminated) of every episode that ended in a (T,) rollout."""
    ends, length = [], 0
    for d, t in zip(done, terminated, strict=True):
        length += 1
        if d:
            ends.append((length, bool(t)))
            length = 0
    return ends


# =========================================================================== classes, spaces
def test_gymnax_classes_spaces_and_params():
    for cls in (GymnaxHighway, GymnaxLegacyHighway):
        env, params = cls.make(FAST, CONFIG)
        assert isinstance(env, Environment)
        assert env.name == f"jaxhighway/{FAST}" and env.num_actions == 5
        assert params is env.default_params
        hash(env)  # gymnax jits with `self` static
        action_space, obs_space = env.action_space(params), env.observation_space(params)
        assert isinstance(action_space, Discrete) and action_space.n == 5
        assert action_space.dtype == jnp.int32 and action_space.shape == ()
        assert isinstance(obs_space, Box) and obs_space.shape == (5, 5)
        assert obs_space.dtype == jnp.float32
        # Checks written against gymnax's classes accept these spaces.
        assert gymnax_space_to_gym_space(action_space).n == 5
        assert gymnax_space_to_gym_space(obs_space).shape == (5, 5)
        assert FlattenObservationWrapper(env).observation_space(params).shape == (25,)
        StickyActionWrapper(env, 0.5)  # raises unless the action space is a gymnax Discrete

    # rejax's own isinstance checks (networks and buffers are chosen from them).
    env, params = GymnaxLegacyHighway.make(FAST, CONFIG)
    algo = rejax.PPO.create(env=env, env_params=params)
    assert algo.discrete and algo.action_dim == 5


def test_max_steps_in_episode_follows_duration():
    env, params = GymnaxHighway.make(FAST, CONFIG)
    steps = params.max_steps_in_episode
    assert int(steps) == MAX_STEPS and jnp.issubdtype(steps.dtype, jnp.integer)
    # Derived from `duration`, so changing one changes the other, traced or not.
    assert int(params.replace(duration=2.5).max_steps_in_episode) == 5
    durations = jnp.array([1.0, 2.5, 3.0, 40.0])
    per_env = jax.jit(jax.vmap(lambda d: params.replace(duration=d).max_steps_in_episode))
    np.testing.assert_array_equal(per_env(durations), [2, 5, 6, 80])


# =========================================================================== step shapes
@pytest.fixture(scope="module")
def rollouts():
    """A random-action rollout of the underlying env, (NUM_ENVS, NUM_STEPS, ...), and at
    each step the 1.x and 0.x adapters stepped from the same state with the same key and
    action."""
    new, params = GymnaxHighway.make(FAST, CONFIG)
    old, _ = GymnaxLegacyHighway.make(FAST, CONFIG)
    base, _ = jaxhighway.make(FAST, CONFIG)
    envs = (new, old)

    def rollout(key):
        k_reset, k_steps = jax.random.split(key)
        reset_obs = [env.reset(k_reset, params)[0] for env in envs]
        first_obs, state = base.reset_env(k_reset, params)

        def body(state, key):
            k_act, k_step = jax.random.split(key)
            action = new.action_space(params).sample(k_act)
            outs = [env.step(k_step, state, action, params) for env in envs]
            out_base = base.step_auto_reset(k_step, state, action, params)
            return out_base[1], (*outs, out_base, action)

        _, outs = jax.lax.scan(body, state, jax.random.split(k_steps, NUM_STEPS))
        return reset_obs, first_obs, outs

    fn = jax.jit(jax.vmap(rollout), compiler_options=FAST_COMPILE)
    reset_obs, first_obs, outs = fn(jax.random.split(jax.random.key(3), NUM_ENVS))
    out_new, out_old, out_base, action = jax.device_get(outs)
    return {
        "env": new, "params": params, "reset_obs": jax.device_get(reset_obs),
        "first_obs": np.asarray(first_obs), "new": out_new, "old": out_old,
        "base": out_base, "action": action,
    }  # fmt: skip


# The adapters call `env.step`, which inside a trace is a nested jit, while the reference
# inlines `env.step_auto_reset`: XLA may then round the observation in the last bit
# differently (seen: 1 ulp in vx); state, reward and flags are bit-equal.
OBS_ATOL = 1e-6


def _assert_matches_base(obs, state, reward, info, base):
    """A step's obs, state, reward and jaxhighway info equal `env.step_auto_reset`'s."""
    b_obs, b_state, b_reward, _, _, b_info = base
    np.testing.assert_allclose(obs, b_obs, rtol=0, atol=OBS_ATOL)
    np.testing.assert_allclose(
        info["final_observation"], b_info["final_observation"], rtol=0, atol=OBS_ATOL
    )
    _assert_trees_equal((state, reward), (b_state, b_reward))
    exact = [k for k in b_info if k != "final_observation"]
    _assert_trees_equal({k: info[k] for k in exact}, {k: b_info[k] for k in exact})


def test_gymnax_step_equals_step_auto_reset(rollouts):
    """1.x: (obs, state, reward, terminated, truncated, info) of `env.step_auto_reset`,
    with gymnax 1.x's "terminated"/"truncated" added to info."""
    for obs in rollouts["reset_obs"]:
        np.testing.assert_array_equal(obs, rollouts["first_obs"])
    obs, state, reward, terminated, truncated, info = rollouts["new"]
    _, _, _, b_terminated, b_truncated, b_info = rollouts["base"]
    _assert_matches_base(obs, state, reward, info, rollouts["base"])
    _assert_trees_equal((terminated, truncated), (b_terminated, b_truncated))
    assert obs.shape == (NUM_ENVS, NUM_STEPS, 5, 5) and reward.shape == (NUM_ENVS, NUM_STEPS)
    assert terminated.dtype == np.bool_ and truncated.dtype == np.bool_
    assert set(info) == set(b_info) | {"terminated", "truncated"}
    np.testing.assert_array_equal(info["terminated"], terminated)
    np.testing.assert_array_equal(info["truncated"], truncated)
    env, params = rollouts["env"], rollouts["params"]
    assert all(bool(env.observation_space(params).contains(o)) for o in obs.reshape(-1, 5, 5))
    assert all(bool(env.action_space(params).contains(a)) for a in rollouts["action"].ravel())


def test_gymnax_legacy_step_equals_step_auto_reset(rollouts):
    """0.x: (obs, state, reward, done, info), done = terminated | truncated, and info
    adds "terminated", "truncated" and "discount"."""
    obs, state, reward, done, info = rollouts["old"]
    _, _, _, b_terminated, b_truncated, b_info = rollouts["base"]
    _assert_matches_base(obs, state, reward, info, rollouts["base"])
    np.testing.assert_array_equal(obs, rollouts["new"][0])  # both call `env.step`
    np.testing.assert_array_equal(done, b_terminated | b_truncated)
    assert done.dtype == np.bool_
    assert set(info) == set(b_info) | {"terminated", "truncated", "discount"}
    np.testing.assert_array_equal(info["terminated"], b_terminated)
    np.testing.assert_array_equal(info["truncated"], b_truncated)
    np.testing.assert_array_equal(info["discount"], 1.0 - b_terminated)
    assert info["discount"].dtype == np.float32
    # Auto-reset: a done step returns the next episode's first observation.
    final = info["final_observation"]
    assert done.any(axis=1).all()  # 6-step episodes within 10 steps
    assert not np.array_equal(final[done], obs[done])
    np.testing.assert_array_equal(final[~done], obs[~done])


def test_episodes_truncate_at_max_steps_in_episode(rollouts):
    """Every episode that is not terminated first is truncated at exactly
    `params.max_steps_in_episode` steps (what rejax's evaluation loops for)."""
    assert int(rollouts["params"].max_steps_in_episode) == MAX_STEPS
    _, _, _, terminated, truncated, _ = rollouts["base"]
    ends = []
    for i in range(NUM_ENVS):
        ends += _episode_ends(terminated[i] | truncated[i], terminated[i])
    assert any(not t for _, t in ends), "no truncation in the rollout: pick other keys"
    for length, was_terminated in ends:
        assert length <= MAX_STEPS and (was_terminated or length == MAX_STEPS)


# =========================================================================== gymnax wrappers
def test_gymnax_wrappers_in_jitted_vmapped_scan():
    """gymnax's wrappers stacked on the 1.x adapter and stepped as PureJaxRL does, with
    gymnax's own `LegacyStepAPIWrapper` outermost (5-tuple, as PureJaxRL unpacks)."""
    env, params = GymnaxHighway.make(FAST, CONFIG)
    stack = LogWrapper(FlattenObservationWrapper(StickyActionWrapper(env, 0.25)))
    wrapped = LegacyStepAPIWrapper(stack)
    obs_space = wrapped.observation_space(params)
    assert isinstance(obs_space, Box) and obs_space.shape == (25,)

    def rollout(key):
        k_reset, k_steps = jax.random.split(key)
        obs, state = wrapped.reset(k_reset, params)

        def body(state, key):
            k_act, k_step = jax.random.split(key)
            action = wrapped.action_space(params).sample(k_act)
            obs, state, reward, done, info = wrapped.step(k_step, state, action, params)
            return state, (obs, reward, done, info)

        _, out = jax.lax.scan(body, state, jax.random.split(k_steps, NUM_STEPS))
        return obs, out

    fn = jax.jit(jax.vmap(rollout), compiler_options=FAST_COMPILE)
    first_obs, out = fn(jax.random.split(jax.random.key(5), NUM_ENVS))
    obs, reward, done, info = jax.device_get(out)
    assert first_obs.shape == (NUM_ENVS, 25) and obs.shape == (NUM_ENVS, NUM_STEPS, 25)
    assert info["final_observation"].shape == (NUM_ENVS, NUM_STEPS, 25)
    assert bool(jax.vmap(obs_space.contains)(obs.reshape(-1, 25)).all())
    terminated = info["terminated"]
    np.testing.assert_array_equal(done, terminated | info["truncated"])
    np.testing.assert_array_equal(info["returned_episode"], done)
    assert done.any()
    # LogWrapper's episode statistics agree with the env's rewards and time limit.
    for i in range(NUM_ENVS):
        ends = _episode_ends(done[i], terminated[i])
        steps = np.flatnonzero(done[i])
        lengths = info["returned_episode_lengths"][i][steps]
        np.testing.assert_array_equal(lengths, [length for length, _ in ends])
        for (length, was_terminated), step in zip(ends, steps, strict=True):
            assert length <= MAX_STEPS and (was_terminated or length == MAX_STEPS)
            episode_return = reward[i, step - length + 1 : step + 1].sum()
            logged = info["returned_episode_returns"][i, step]
            np.testing.assert_allclose(logged, episode_return, rtol=1e-6)


# =========================================================================== rejax
REJAX_CONFIG = {"vehicles_count": 5, "duration": 5}


def test_rejax_ppo_trains_on_legacy_env():
    """rejax 0.1.3 PPO as its README calls it, on the gymnax 0.x shape (a few updates)."""
    env, params = GymnaxLegacyHighway.make(FAST, REJAX_CONFIG)
    algo = rejax.PPO.create(
        env=env, env_params=params, total_timesteps=64, eval_freq=64, num_envs=4,
        num_steps=8, num_epochs=1, num_minibatches=2, skip_initial_evaluation=True,
    )  # fmt: skip
    ts, (lengths, returns) = jax.jit(algo.train, compiler_options=FAST_COMPILE)(jax.random.key(0))
    assert lengths.shape == returns.shape == (1, 128)  # one evaluation of 128 episodes
    assert np.isfinite(returns).all() and (returns >= 0).all()
    # rejax's evaluation runs until done or `max_steps_in_episode`.
    assert ((lengths >= 1) & (lengths <= int(params.max_steps_in_episode))).all()
    assert int(ts.global_step) == 64  # 2 iterations x 8 steps x 4 envs
    assert all(np.isfinite(leaf).all() for leaf in jax.tree.leaves(ts.actor_ts.params))


@pytest.mark.slow  # moved out of the default suite (its time budget); run with -m slow
def test_rejax_dqn_trains_on_legacy_env():
    """rejax 0.1.3 DQN (replay buffer shaped from the gymnax spaces), a few updates."""
    env, params = GymnaxLegacyHighway.make(FAST, REJAX_CONFIG)
    algo = rejax.DQN.create(
        env=env, env_params=params, total_timesteps=64, eval_freq=64, num_envs=2,
        buffer_size=64, fill_buffer=16, batch_size=8, skip_initial_evaluation=True,
    )  # fmt: skip
    ts, (lengths, returns) = jax.jit(algo.train, compiler_options=FAST_COMPILE)(jax.random.key(0))
    assert lengths.shape == returns.shape == (1, 128)
    assert np.isfinite(returns).all()
    assert ((lengths >= 1) & (lengths <= int(params.max_steps_in_episode))).all()
    assert int(ts.global_step) >= 64 and int(ts.replay_buffer.num_entries) > 16
    assert all(np.isfinite(leaf).all() for leaf in jax.tree.leaves(ts.q_ts.params))


# =========================================================================== without gymnax
def test_works_duck_typed_without_gymnax():
    """With gymnax unimportable the module falls back to a plain base class and the spaces
    of `jaxhighway.adapters.spaces`, with the same API."""
    code = textwrap.dedent(
        """
        import sys
        sys.modules["gymnax"] = None  # import gymnax now raises ImportError
        import jax
        from jaxhighway.adapters import gymnax as adapter, spaces

        assert not adapter.HAS_GYMNAX and adapter.Environment is adapter.PlainEnvironment
        config = {"vehicles_count": 5, "duration": 3, "policy_frequency": 2}
        new, _ = adapter.GymnaxHighway.make("highway-fast-v0", config)
        env, params = adapter.GymnaxLegacyHighway.make("highway-fast-v0", config)
        for e in (new, env):
            assert isinstance(e, adapter.PlainEnvironment)
            assert type(e.action_space(params)) is spaces.Discrete
            assert type(e.observation_space(params)) is spaces.Box
        assert int(params.max_steps_in_episode) == 6
        key = jax.random.key(0)
        obs, state = env.reset(key, params)
        assert bool(env.observation_space(params).contains(obs))
        action = env.action_space(params).sample(key)
        assert bool(env.action_space(params).contains(action))
        obs, state, reward, done, info = env.step(key, state, action, params)
        assert obs.shape == (5, 5) and done.shape == () and info["discount"].shape == ()
        loaded = {name.split(".")[0] for name, module in sys.modules.items() if module}
        assert "gymnax" not in loaded
        """
    )
    env = {**os.environ, "XLA_FLAGS": "--xla_backend_optimization_level=0"}  # see FAST_COMPILE
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120, env=env)
