"""Tabular Q-learning on a discrete observation, the whole loop in `jit`, many envs at once.

Origin: Watkins & Dayan 1992 (Q-learning); the batched form is this project's. The env's
observation must be a state index in [0, num_states) per agent (a `jaxhighway.with_observation`
env, e.g. `examples/danger_space.py`'s danger index), the action discrete.

Each iteration steps `num_envs` envs once (epsilon-greedy over the table, one key per env)
and applies one Q-learning update per visited (state, action) cell with the mean TD error
of this iteration's transitions in that cell:

    Q[s, a] += lr * mean over the cell's transitions of
               (r + gamma * (1 - terminated) * max_a' Q[s', a'] - Q[s, a])

With one env it is Watkins' rule; with many it is that rule on the cell's average
transition, so the step size does not grow with how many envs visit a cell at once. As in
`algos.dqn`: `s'` is the true next observation (`info["final_observation"]`, before an
auto-reset), truncation bootstraps and termination does not, and transitions of an agent
that crashed earlier in the episode are ignored.
"""

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from algos.common import track_episodes
from algos.dqn import linear_epsilon

NAME = "tabular_q"


@dataclasses.dataclass(frozen=True)
class Config:
    """Tabular Q-learning (the env and its state count are given to `make_train_fns`)."""

    num_envs: int = 256
    """Parallel environments stepped together."""
    total_timesteps: int = 500_000
    """Total env steps (summed over envs)."""
    lr: float = 0.1
    """Step size of the Q update."""
    gamma: float = 0.9
    """Discount factor."""
    exploration_initial_eps: float = 1.0
    """Initial epsilon of the epsilon-greedy policy."""
    exploration_final_eps: float = 0.05
    """Final epsilon."""
    exploration_fraction: float = 0.5
    """Fraction of training over which epsilon decays linearly."""
    seed: int = 0
    """Base seed."""

    def __post_init__(self):
        for name in ("num_envs", "total_timesteps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}={getattr(self, name)} must be >= 1")
        if not 0.0 < self.lr <= 1.0:
            raise ValueError(f"lr={self.lr} must be in (0, 1]")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"gamma={self.gamma} must be in [0, 1]")
        for name in ("exploration_initial_eps", "exploration_final_eps", "exploration_fraction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name}={getattr(self, name)} must be in [0, 1]")


class RunnerState(NamedTuple):
    q: jax.Array  # (num_states, num_actions) float32
    visits: jax.Array  # (num_states, num_actions) int32, transitions seen per cell
    env_state: Any  # batched over num_envs
    last_obs: jax.Array  # (num_envs, num_agents) int32 state indices
    alive: jax.Array  # (num_envs, num_agents)
    ep_return: jax.Array  # (num_envs, num_agents)
    ep_crashed: jax.Array  # (num_envs, num_agents)
    ep_length: jax.Array  # (num_envs,)
    env_steps: jax.Array  # () int32
    rng: jax.Array


class TrainFns(NamedTuple):
    init: Callable[[jax.Array], RunnerState]
    iteration: Callable[[RunnerState, Any], tuple[RunnerState, dict[str, jax.Array]]]
    num_iterations: int


def q_update(
    q: jax.Array,
    state: jax.Array,
    action: jax.Array,
    reward: jax.Array,
    next_state: jax.Array,
    terminated: jax.Array,
    valid: jax.Array,
    lr: float,
    gamma: float,
) -> tuple[jax.Array, jax.Array]:
    """One batched Q-learning update (the module docstring's rule).

    Args:
        q: (num_states, num_actions) table.
        state, action, next_state: (B,) int32.
        reward: (B,) float; terminated, valid: (B,) bool.

    Returns:
        (the updated table, (num_states, num_actions) int32 count of valid transitions
        per cell in this batch).
    """
    num_states, num_actions = q.shape
    target = reward + gamma * (1.0 - terminated.astype(q.dtype)) * jnp.max(q[next_state], axis=-1)
    td = jnp.where(valid, target - q[state, action], 0.0)
    cell = state * num_actions + action
    td_sum = jax.ops.segment_sum(td, cell, num_states * num_actions)
    count = jax.ops.segment_sum(valid.astype(jnp.int32), cell, num_states * num_actions)
    step = lr * td_sum / jnp.maximum(count, 1).astype(q.dtype)
    return q + step.reshape(q.shape), count.reshape(q.shape)


def greedy_action(q: jax.Array, obs: jax.Array) -> jax.Array:
    """argmax_a Q[obs, a] for state indices `obs` (any shape) -> int32 of that shape."""
    return jnp.argmax(q[obs], axis=-1).astype(jnp.int32)


def make_train_fns(config: Config, env, env_params, num_states: int) -> TrainFns:
    """`init(rng)` and `iteration(runner_state, _)` (pure, vmappable over seeds) for an env
    whose observation is a state index in [0, num_states) per agent.

    Raises:
        ValueError: a non-integer observation, a continuous action type, num_states < 1.
    """
    if num_states < 1:
        raise ValueError(f"num_states={num_states} must be >= 1")
    if not jnp.issubdtype(getattr(env, "observation_dtype", jnp.float32), jnp.integer):
        raise ValueError(
            "tabular Q-learning needs an integer observation (a state index per agent): wrap "
            "the env with jaxhighway.with_observation (see examples/danger_space.py)"
        )
    if env.env_config.action_type == "ContinuousAction":
        raise ValueError("tabular Q-learning needs a discrete action type; got ContinuousAction")
    num_envs, num_agents, num_actions = config.num_envs, env.num_agents, env.num_actions
    expected = (num_agents,) if env.multi_agent else ()
    if tuple(env.observation_shape) != expected:
        raise ValueError(
            f"the observation must be one state index per agent, shape {expected}; got "
            f"{tuple(env.observation_shape)}"
        )
    num_iterations = config.total_timesteps // num_envs
    agent_axis = (
        (lambda x: x.reshape((num_envs, num_agents))) if not env.multi_agent else (lambda x: x)
    )
    env_action = (lambda a: a[:, 0]) if not env.multi_agent else (lambda a: a)

    def init(rng) -> RunnerState:
        rng, key_env = jax.random.split(rng)
        obs, env_state = jax.vmap(env.reset_env, in_axes=(0, None))(
            jax.random.split(key_env, num_envs), env_params
        )
        zeros = jnp.zeros((num_envs, num_agents))
        return RunnerState(
            q=jnp.zeros((num_states, num_actions), jnp.float32),
            visits=jnp.zeros((num_states, num_actions), jnp.int32),
            env_state=env_state,
            last_obs=agent_axis(obs).astype(jnp.int32),
            alive=jnp.ones((num_envs, num_agents), bool),
            ep_return=zeros.astype(jnp.float32),
            ep_crashed=zeros.astype(bool),
            ep_length=jnp.zeros((num_envs,), jnp.int32),
            env_steps=jnp.zeros((), jnp.int32),
            rng=rng,
        )

    def iteration(rs: RunnerState, unused=None):
        rng, key_eps, key_rand, key_step = jax.random.split(rs.rng, 4)
        epsilon = linear_epsilon(config, rs.env_steps)
        greedy = greedy_action(rs.q, rs.last_obs)
        env_keys = jax.random.split(key_rand, num_envs)
        random = jax.vmap(lambda k: jax.random.randint(k, (num_agents,), 0, num_actions))(env_keys)
        explore = jax.vmap(lambda k: jax.random.uniform(k, (num_agents,)))(
            jax.random.split(key_eps, num_envs)
        )
        action = jnp.where(explore < epsilon, random, greedy).astype(jnp.int32)
        obs, env_state, reward, terminated, truncated, info = jax.vmap(
            env.step_auto_reset, in_axes=(0, 0, 0, None)
        )(jax.random.split(key_step, num_envs), rs.env_state, env_action(action), env_params)
        reward, terminated = agent_axis(reward), agent_axis(terminated)
        next_state = agent_axis(info["final_observation"]).astype(jnp.int32)
        valid = rs.alive
        q, count = q_update(
            rs.q, rs.last_obs.reshape(-1), action.reshape(-1), reward.reshape(-1),
            next_state.reshape(-1), terminated.reshape(-1), valid.reshape(-1),
            config.lr, config.gamma,
        )  # fmt: skip

        sums, episodes = track_episodes(rs, reward, agent_axis(info["crashed"]), terminated,
                                        info["done"], agent_axis(info["speed"]))  # fmt: skip
        visits = rs.visits + count
        stats = {
            "env_steps": rs.env_steps + num_envs,
            **sums,
            "epsilon": epsilon,
            "visited_cells": jnp.sum(visits > 0),
        }
        rs = RunnerState(
            q=q,
            visits=visits,
            env_state=env_state,
            last_obs=agent_axis(obs).astype(jnp.int32),
            **episodes,
            env_steps=rs.env_steps + num_envs,
            rng=rng,
        )
        return rs, stats

    return TrainFns(init, iteration, num_iterations)
