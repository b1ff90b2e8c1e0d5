"""`jaxhighway.cpu`: splitting an env batch across CPU host devices.

The device count is fixed when XLA's CPU backend starts, so the split runs in a fresh
subprocess.
"""

import os
import subprocess
import sys
import textwrap

import pytest

import jaxhighway.cpu

SPLIT_CHECK = textwrap.dedent(
    """
    import jaxhighway.cpu
    assert jaxhighway.cpu.use_cpu_cores(2) == 2
    import jax, jax.numpy as jnp
    import numpy as np
    from jax.sharding import PartitionSpec as P
    import jaxhighway
    assert len(jax.devices()) == 2, jax.devices()
    env, params = jaxhighway.make("highway-v0", {"vehicles_count": 12})
    num_envs = 4
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(
        jax.random.split(jax.random.key(0), num_envs), params)
    step = jax.vmap(env.step, in_axes=(0, 0, 0, None))  # the public step, inside shard_map

    def rollout(state, actions, keys, params):
        def body(state, inputs):
            action, key = inputs
            obs, state, reward, term, trunc, info = step(key, state, action, params)
            return state, (obs, reward)
        return jax.lax.scan(body, state, (actions, keys))

    actions = jax.random.randint(jax.random.key(2), (6, num_envs), 0, 5)
    keys = jax.random.split(jax.random.key(1), (6, num_envs))
    envs, steps_envs = P(jaxhighway.cpu.ENV_AXIS), P(None, jaxhighway.cpu.ENV_AXIS)
    split = jax.jit(jax.shard_map(
        rollout, mesh=jaxhighway.cpu.env_mesh(), in_specs=(envs, steps_envs, steps_envs, P()),
        out_specs=(envs, steps_envs), check_vma=False))
    got = split(state, actions, keys, params)
    want = jax.jit(rollout)(state, actions, keys, params)
    assert {d for leaf in jax.tree.leaves(got) for d in leaf.devices()} == set(jax.devices())
    for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        np.testing.assert_array_equal(np.asarray(g), np.asarray(w))
    try:
        jaxhighway.cpu.use_cpu_cores(2)
    except RuntimeError as e:
        assert "before JAX initialises" in str(e)
    else:
        raise AssertionError("use_cpu_cores after backend start must raise")
    print("split ok")
    """
)


def test_split_across_cpu_devices_matches_one_device():
    """With the batch split over 2 host devices (`env.step` inside `shard_map`), every
    env's trajectory (state, observations, rewards over 6 steps with auto-reset) equals
    the one-device run."""
    # both sides compile with the same (compile-time saving) flag: they must be equal
    env = {**os.environ, "XLA_FLAGS": "--xla_backend_optimization_level=0"}
    out = subprocess.run(
        [sys.executable, "-c", SPLIT_CHECK], capture_output=True, text=True, timeout=600, env=env
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert "split ok" in out.stdout


def test_use_cpu_cores_rejects_bad_counts():
    with pytest.raises(ValueError, match="num_devices must be >= 1"):
        jaxhighway.cpu.use_cpu_cores(0)
    assert jaxhighway.cpu.use_cpu_cores(1) == 1  # one device: nothing to change
    assert jaxhighway.cpu.usable_cores() >= 1


@pytest.mark.slow  # moved out of the default suite (its time budget); run with -m slow
def test_chunked_step_equals_one_batch():
    """Stepping 8 envs as 4 sequential chunks of 2 gives the same trajectories, bit for
    bit, as one batch of 8."""
    import jax
    import numpy as np

    import jaxhighway

    env, params = jaxhighway.make("highway-v0", {"vehicles_count": 12})
    num_envs = 8
    _, state = jax.vmap(env.reset_env, in_axes=(0, None))(
        jax.random.split(jax.random.key(0), num_envs), params
    )
    vmapped = jax.vmap(env.step_auto_reset, in_axes=(0, 0, 0, None))

    def step(keys, state, actions):
        return vmapped(keys, state, actions, params)

    keys = jax.random.split(jax.random.key(1), num_envs)
    actions = jax.random.randint(jax.random.key(2), (num_envs,), 0, 5)
    want = jax.jit(step)(keys, state, actions)
    got = jax.jit(jaxhighway.cpu.chunked(step, 2))(keys, state, actions)
    for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        np.testing.assert_array_equal(np.asarray(g), np.asarray(w))
    with pytest.raises(ValueError, match="chunk_size must be >= 1"):
        jaxhighway.cpu.chunked(step, 0)
