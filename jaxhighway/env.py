"""What every jaxhighway env shares: gymnax's contract (jitted `reset`/`step`, traced into the
caller's transformations), auto-reset, action checks and the episode's end. Port of
highway_env/envs/common/abstract.py::AbstractEnv.step (highway-env 1.12.1); the straight
road's env is `jaxhighway.straight_road_env`, the road networks' `jaxhighway.network_env`."""

import functools
import json
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax._src import core as jax_core

from jaxhighway.actions import action_ids, check_action
from jaxhighway.continuous_actions import (
    check_continuous_action,
    commands,
    speed_limits,
)
from jaxhighway.continuous_actions import steering_tangent as command_tangent
from jaxhighway.params import EnvConfig, EnvParams
from jaxhighway.types import EnvState
from jaxhighway.utils import compiler_options, float_dtype


@functools.cache
def _shared_jits(options: tuple) -> tuple:
    """(top-level reset, top-level step, traced reset, traced step), each jitted with the
    env as its static first argument. Top-level calls compile with the CPU options (a
    checked env has checked the action on the host: no device checks); XLA accepts
    compiler options only on a top-level jit, so calls from inside a trace use plain
    jits."""

    def reset(env, key, params):
        return env.reset_env(key, params)

    def top_step(env, key, state, action, params):
        return env._step_auto_reset(key, state, action, params, device_checks=False)

    def traced_step(env, key, state, action, params):
        return env.step_auto_reset(key, state, action, params)

    top = {"static_argnums": 0, "compiler_options": dict(options)}
    return (jax.jit(reset, **top), jax.jit(top_step, **top),
            jax.jit(reset, static_argnums=0), jax.jit(traced_step, static_argnums=0))  # fmt: skip


class Env:
    """What every jaxhighway env shares: gymnax's contract (`reset`/`step` jitted at top
    level with `jaxhighway.compiler_options()`, traced into the caller's transformations
    otherwise), auto-reset, the checked-action mode, and the spaces.

    Subclasses set `env_config` fields and implement `reset_env(key, params)`,
    `observe(state)` and `_step_env(key, state, action, params, device_checks)`.
    """

    def __init__(
        self,
        config: EnvConfig,
        resolved: dict[str, Any],
        checked: bool = False,
        bit_exact: bool = False,
    ):
        self.env_config = config
        self.config = resolved
        # Every config key, static ones read at trace time included (equal envs trace alike).
        self._config_text = json.dumps(resolved, sort_keys=True, default=repr)
        self.checked = checked
        self.bit_exact = bit_exact
        self.controlled = np.asarray(config.controlled_index, np.int32)
        # The jitted reset/step take the env as a static argument, so that equal envs (a
        # second `make` of the same config) share one compiled program.
        top_reset, top_step, traced_reset, traced_step = _shared_jits(
            tuple(sorted(compiler_options().items()))
        )
        self._reset = functools.partial(top_reset, self)
        self._step = functools.partial(top_step, self)
        self._traced_reset = functools.partial(traced_reset, self)
        self._traced_step = functools.partial(traced_step, self)

    def _key(self):
        return (type(self), self.env_config, self._config_text, self.checked, self.bit_exact)

    def __hash__(self) -> int:
        # Equal configs share jit caches (`self` is a static argument).
        return hash(self._key())

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Env) and self._key() == other._key()

    # ------------------------------------------------------------------ spaces
    @property
    def num_agents(self) -> int:
        return self.env_config.controlled_vehicles

    @property
    def multi_agent(self) -> bool:
        return self.env_config.multi_agent_observation

    @property
    def num_actions(self) -> int:
        return self.env_config.num_actions

    @property
    def observation_shape(self) -> tuple[int, ...]:
        single = self.env_config.single_observation_shape
        return (self.num_agents, *single) if self.multi_agent else single

    @property
    def action_shape(self) -> tuple[int, ...]:
        c = self.env_config
        agents = (self.num_agents,) if c.multi_agent_action else ()
        if c.action_type == "ContinuousAction":
            return (*agents, c.action_size)
        return agents

    def _checked_action(self, action) -> np.ndarray:
        """`action` as one dtype and shape per env (host-side, concrete values), so that
        ints, NumPy ints, integral floats and bools compile one step; ValueError if bad."""
        if self.env_config.action_type == "ContinuousAction":
            check_continuous_action(action, self.env_config, self.num_agents)
            return np.asarray(action, float_dtype())
        check_action(action, self.env_config, self.num_agents)
        ids = np.asarray(action).astype(np.int32)
        return ids.reshape(()) if self.num_agents == 1 else ids

    def _continuous_action(self, action: Array, device_checks: bool) -> Array:
        """ContinuousAction's action as an array (shape checked statically); with
        `device_checks`, a host callback raises on a non-finite entry."""
        action = jnp.asarray(action)
        # The shape and dtype are static: checked on zeros of them, also under a trace.
        check_continuous_action(np.zeros(action.shape, action.dtype), self.env_config,
                                self.num_agents)  # fmt: skip
        if device_checks:
            bad = functools.partial(_raise_if_bad_continuous, self.env_config, self.num_agents)
            jax.debug.callback(bad, jnp.any(~jnp.isfinite(action)), action)
        return action

    def _action_ids(self, action: Array, device_checks: bool) -> Array:
        """(num_agents,) action ids (-1 where invalid); with `device_checks`, a host
        callback raises on a bad action."""
        ids = action_ids(action, self.env_config, self.num_agents)
        if device_checks:
            bad_action = functools.partial(_raise_if_bad_action, self.env_config, self.num_agents)
            jax.debug.callback(bad_action, jnp.any(ids < 0), action)
        return ids

    def _command(self, action, dtype, device_checks: bool):
        """The kinematic Vehicles' command of one env step (ContinuousAction,
        DiscreteAction): (acceleration [m/s2], tan steering, min speed, max speed [m/s],
        steering [rad]), (num_agents,) each, held over the step's frames
        (`continuous_actions`; the angle itself for BicycleVehicles)."""
        c = self.env_config
        if c.action_type == "DiscreteAction":
            action = self._action_ids(action, device_checks)
        else:
            action = self._continuous_action(action, device_checks)
        acc, steering = commands(action, c, self.num_agents, dtype, self.bit_exact)
        low, high = speed_limits(c, self.num_agents, dtype)
        return acc, command_tangent(steering, self.bit_exact), low, high, steering

    def episode_step_bound(self, params) -> int:
        """Env steps after which an episode has surely ended (host int, for fixed-length
        evaluation rollouts): the time limit's steps, or the scenario's cap where
        highway-env has no time limit (merge-v0: 200, as EnvPool's)."""
        duration = float(np.max(np.asarray(params.duration)))
        if np.isfinite(duration):
            return int(np.ceil(duration * self.env_config.policy_frequency))
        return int(params.episode_step_cap)

    def step_env(
        self, key: Array, state: EnvState, action: Array, params: EnvParams
    ) -> tuple[Array, EnvState, Array, Array, Array, dict[str, Any]]:
        """One env step (policy period) without auto-reset. `key` is unused (dynamics are
        deterministic) and kept for API symmetry. A checked env raises from a host
        callback on a bad action."""
        return self._step_env(key, state, action, params, self.checked)

    # ------------------------------------------------------------------ jitted API
    def reset(self, key: Array, params: EnvParams) -> tuple[Array, EnvState]:
        """Sample a new episode (jitted; also callable inside the caller's transformations)."""
        if _top_level():
            return self._reset(key, params)
        return self._traced_reset(key, params)

    def step(
        self, key: Array, state: EnvState, action: Array, params: EnvParams
    ) -> tuple[Array, EnvState, Array, Array, Array, dict[str, Any]]:
        """One env step with auto-reset; `info["final_observation"]` is the pre-reset obs.

        Jitted, and callable inside the caller's `jit`/`vmap`/`scan`/`shard_map`. With
        `checked=True`, a bad action raises: a `ValueError` at top level, an error raised
        from a host callback (a `JaxRuntimeError` carrying the same message) inside a
        trace.
        """
        if not _top_level():
            return self._traced_step(key, state, action, params)
        if self.checked:
            action = self._checked_action(action)
        return self._step(key, state, action, params)

    def step_auto_reset(
        self, key: Array, state: EnvState, action: Array, params: EnvParams
    ) -> tuple[Array, EnvState, Array, Array, Array, dict[str, Any]]:
        """`step` without its jit (the function `step` compiles)."""
        return self._step_auto_reset(key, state, action, params, self.checked)

    def _step_auto_reset(self, key, state, action, params, device_checks: bool):
        key_step, key_reset = jax.random.split(key)
        obs_st, state_st, reward, terminated, truncated, info = self._step_env(
            key_step, state, action, params, device_checks
        )
        obs_re, state_re = self.reset_env(key_reset, params)
        done = info["done"]
        state = jax.tree.map(lambda r, s: jnp.where(done, r, s), state_re, state_st)
        obs = jnp.where(done, obs_re, obs_st)
        info["final_observation"] = obs_st
        return obs, state, reward, terminated, truncated, info


def episode_end(terminated: Array, time_up: Array, config: EnvConfig) -> tuple[Array, Array]:
    """(whether the episode terminated, per-agent truncated) from per-agent `terminated`
    (num_agents,) and the time limit: the episode ends as `multi_agent_termination`
    says (agent 0 as highway-env, any or all agents), and an agent that has not
    terminated when it ends is truncated."""
    episode_terminated = {
        "agent_0": terminated[0],
        "any": jnp.any(terminated),
        "all": jnp.all(terminated),
    }[config.multi_agent_termination]
    return episode_terminated, time_up | (episode_terminated & ~terminated)


def _top_level() -> bool:
    """Whether no JAX transformation is tracing the caller (its arguments are concrete)."""
    return jax_core.trace_state_clean()


def _raise_if_bad_action(config: EnvConfig, num_agents: int, bad, action) -> None:
    if np.any(bad):
        check_action(action, config, num_agents)


def _raise_if_bad_continuous(config: EnvConfig, num_agents: int, bad, action) -> None:
    if np.any(bad):
        check_continuous_action(action, config, num_agents)
