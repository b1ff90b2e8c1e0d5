"""Tests of algos/replay.py: the per-env ring buffer stores every env step where it
should, overwrites the oldest, and samples each env's share from its filled slots only."""

import jax
import jax.numpy as jnp
import numpy as np

from algos import replay

NUM_ENVS, CAPACITY, NUM_AGENTS = 3, 4, 2


def _stored(steps: int):
    """Storage after `steps` adds; the item of (step t, env e, agent a) is 100 t + 10 e + a."""
    storage = replay.init({"x": jnp.zeros((), jnp.int32)}, NUM_ENVS, CAPACITY, NUM_AGENTS)
    grid = 10 * np.arange(NUM_ENVS)[:, None] + np.arange(NUM_AGENTS)
    for t in range(steps):
        storage = replay.add(storage, {"x": jnp.asarray(100 * t + grid)}, jnp.int32(t))
    return storage


def test_ring_keeps_the_last_capacity_steps_of_every_env():
    storage = _stored(6)  # steps 4 and 5 overwrote slots 0 and 1
    assert storage["x"].shape == (NUM_ENVS, CAPACITY, NUM_AGENTS)
    np.testing.assert_array_equal(storage["x"][1, :, 0], [410, 510, 210, 310])
    np.testing.assert_array_equal(
        replay.step_items(_stored(2), 1)["x"], [100, 101, 110, 111, 120, 121]
    )
    assert int(replay.filled(storage, jnp.int32(6))) == CAPACITY
    assert int(replay.filled(storage, jnp.int32(3))) == 3


def test_samples_come_per_env_from_filled_slots_only():
    storage = _stored(2)
    keys = jax.random.split(jax.random.key(0), NUM_ENVS)
    batch = np.asarray(replay.sample(storage, jnp.int32(2), keys, 64)["x"])
    assert batch.shape == (NUM_ENVS * 64,)
    for e in range(NUM_ENVS):
        share = batch[64 * e : 64 * (e + 1)]
        expected = {100 * t + 10 * e + a for t in range(2) for a in range(NUM_AGENTS)}
        assert set(share.tolist()) == expected  # all 4 items of env e drawn, nothing else


def test_each_envs_draws_depend_on_its_own_key_only():
    storage = _stored(4)
    keys = jax.random.split(jax.random.key(1), NUM_ENVS)
    other = keys.at[0].set(jax.random.key(7))
    a = np.asarray(replay.sample(storage, jnp.int32(4), keys, 8)["x"])
    b = np.asarray(replay.sample(storage, jnp.int32(4), other, 8)["x"])
    np.testing.assert_array_equal(a[8:], b[8:])
    assert not np.array_equal(a[:8], b[:8])
