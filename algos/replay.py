"""A replay buffer kept per env, sampled in equal shares per env: the same samples on any
device count (`algos.parallel`), each device storing and learning from its own envs.

Layout: every leaf of the stored pytree is (num_envs, capacity, num_agents, ...): env e's
transitions of its last `capacity` env steps, in a ring. Step t (counting from 0) goes to
slot t % capacity. A minibatch takes `per_env` transitions of every env, each drawn
uniformly (with replacement) from the env's filled slots and agents, with the env's own
key: a stratified version of a uniform draw over the whole buffer (every env adds the
same number of transitions per step, so it holds the same share of the buffer).
"""

from typing import Any

import jax
import jax.numpy as jnp


def init(item: Any, num_envs: int, capacity: int, num_agents: int) -> Any:
    """Empty storage for transitions shaped like `item` (one agent's, unbatched)."""
    return jax.tree.map(
        lambda x: jnp.zeros((num_envs, capacity, num_agents, *x.shape), x.dtype), item
    )


def add(storage: Any, transitions: Any, step: jax.Array) -> Any:
    """Store one env step's transitions, leaves (num_envs, num_agents, ...), as env
    step `step` (int32 scalar: slot step % capacity)."""

    def put(buffer, x):
        slot = step % buffer.shape[1]
        return jax.lax.dynamic_update_index_in_dim(buffer, x.astype(buffer.dtype), slot, 1)

    return jax.tree.map(put, storage, transitions)


def filled(storage: Any, steps: jax.Array) -> jax.Array:
    """Number of filled slots per env after `steps` env steps were added."""
    return jnp.minimum(steps, jax.tree.leaves(storage)[0].shape[1])


def sample(storage: Any, steps: jax.Array, keys: jax.Array, per_env: int) -> Any:
    """`per_env` transitions of every env of `storage`, after `steps` adds.

    Args:
        storage: leaves (num_envs, capacity, num_agents, ...).
        steps: () int32, env steps added so far (>= 1).
        keys: (num_envs,) one key per env.

    Returns:
        Leaves (num_envs * per_env, ...), env-major.
    """
    num_agents = jax.tree.leaves(storage)[0].shape[2]
    count = filled(storage, steps) * num_agents

    def one_env(env_storage, key):
        index = jax.random.randint(key, (per_env,), 0, count)
        slot, agent = index // num_agents, index % num_agents
        return jax.tree.map(lambda x: x[slot, agent], env_storage)

    batch = jax.vmap(one_env)(storage, keys)
    return jax.tree.map(lambda x: x.reshape((-1, *x.shape[2:])), batch)


def step_items(storage: Any, step: int) -> Any:
    """The transitions stored for env step `step` (< capacity), (num_envs * num_agents,
    ...) env-major, as they were added."""
    return jax.tree.map(lambda x: x[:, step].reshape((-1, *x.shape[3:])), storage)
