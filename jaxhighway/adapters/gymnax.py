"""gymnax 0.x-shaped env, so PureJaxRL-era scripts run unchanged.

    env, env_params = GymnaxLegacyHighway.make("highway-fast-v0")
    obs, state = env.reset(key, env_params)
    obs, state, reward, done, info = env.step(key, state, action, env_params)

`step` auto-resets (the returned obs is the next episode's first when `done`), with
`done = terminated | truncated`; `info` adds "terminated", "truncated", "discount"
(1 - terminated) and "final_observation". `reset`/`step` are jitted with `self` static
(hashed by identity), as gymnax 0.x's `Environment`; `reset_env`/`step_env` are the
un-jitted, non-resetting versions. Spaces are minimal duck-typed `Box`/`Discrete` with
`sample(key)`, `contains(x)`, `shape`, `dtype`, `low`/`high` or `n`.
"""

from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
from jax import Array

import jaxhighway
from jaxhighway.adapters.spaces import Box, Discrete
from jaxhighway.params import EnvParams
from jaxhighway.types import EnvState


class GymnaxLegacyHighway:
    """gymnax 0.x `Environment` API over a jaxhighway env (single- or multi-agent; with a
    multi-agent config, reward and done get a leading agent axis)."""

    def __init__(self, env_id: str = "highway-v0", config: dict | None = None):
        self.env, self._default_params = jaxhighway.make(env_id, config)
        self.config = self.env.config
        self.env_id = env_id

    @classmethod
    def make(cls, env_id: str = "highway-v0", config: dict | None = None):
        """(env, default_params), like `gymnax.make`."""
        env = cls(env_id, config)
        return env, env.default_params

    @property
    def default_params(self) -> EnvParams:
        return self._default_params

    @property
    def name(self) -> str:
        return f"jaxhighway/{self.env_id}"

    @property
    def num_actions(self) -> int:
        return self.env.num_actions

    def observation_space(self, params: EnvParams | None = None) -> Box:
        return Box(-jnp.inf, jnp.inf, self.env.observation_shape, jnp.float32)

    def action_space(self, params: EnvParams | None = None) -> Discrete:
        return Discrete(self.env.num_actions)

    @partial(jax.jit, static_argnums=(0,))
    def reset(self, key: Array, params: EnvParams | None = None) -> tuple[Array, EnvState]:
        return self.reset_env(key, self.default_params if params is None else params)

    @partial(jax.jit, static_argnums=(0,))
    def step(
        self, key: Array, state: EnvState, action: Array, params: EnvParams | None = None
    ) -> tuple[Array, EnvState, Array, Array, dict[str, Any]]:
        params = self.default_params if params is None else params
        obs, state, reward, terminated, truncated, info = self.env.step_auto_reset(
            key, state, action, params
        )
        return obs, state, reward, terminated | truncated, self._info(info, terminated, truncated)

    def reset_env(self, key: Array, params: EnvParams) -> tuple[Array, EnvState]:
        return self.env.reset_env(key, params)

    def step_env(self, key: Array, state: EnvState, action: Array, params: EnvParams):
        obs, state, reward, terminated, truncated, info = self.env.step_env(
            key, state, action, params
        )
        return obs, state, reward, terminated | truncated, self._info(info, terminated, truncated)

    @staticmethod
    def _info(info: dict, terminated: Array, truncated: Array) -> dict:
        return {
            **info,
            "terminated": terminated,
            "truncated": truncated,
            "discount": 1.0 - terminated.astype(jnp.float32),
        }
